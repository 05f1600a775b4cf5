"""maglevctl: hierarchical dual-rate control design for maglev platforms."""

__version__ = "0.1.0"
