"""Plant spec models, their YAML reading and their schema (files: :mod:`maglevctl.io.specs`)."""

from maglevctl.domain.spec.load import LoadedSpec, read_spec_mapping, sha256_text, validate_schema
from maglevctl.domain.spec.model import Actuator, DiscreteTF, PlantSpec

__all__ = [
    "Actuator",
    "DiscreteTF",
    "LoadedSpec",
    "PlantSpec",
    "read_spec_mapping",
    "sha256_text",
    "validate_schema",
]
