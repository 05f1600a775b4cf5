"""The plant spec a design carries: embedded copy or a matching file."""

from __future__ import annotations

import json

from maglevctl.domain.design import Design
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec import LoadedSpec, PlantSpec, sha256_text, validate_spec


def spec_of_design(design: Design, plant: LoadedSpec | None = None) -> PlantSpec:
    """The plant spec a design came from: the embedded copy, or ``plant`` if its hash matches."""
    if plant is not None:
        if plant.sha256 != design.plant_sha256:
            raise InputFileError(
                f"{plant.path}: plant spec sha256 {plant.sha256[:12]}... does not match the one the design was "
                f"made from ({design.plant_sha256[:12]}...); re-run design-local with this spec"
            )
        return plant.spec
    if sha256_text(design.plant_text) != design.plant_sha256:
        raise InputFileError("design file's embedded plant spec does not match its recorded sha256")

    return validate_spec(json.loads(design.plant_json))


