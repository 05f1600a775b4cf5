"""The package's version, in a module of its own (every artefact records it; nothing here imports)."""

__version__ = "0.1.0"
