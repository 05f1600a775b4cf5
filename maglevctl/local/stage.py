"""design-local as a stage: controllers, local-only analysis and the /local part of a design."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from maglevctl.domain.threads import small_dense_blas
from maglevctl.domain.design import Design
from maglevctl.domain.spec import LoadedSpec
from maglevctl.local.design import (
    LocalOnlyAnalysis,
    design_local_controllers,
    local_only_analysis,
    to_local_controller,
)
from maglevctl.local.hinf import MixsynDesign

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class LocalStage:
    """What design-local produced: the /local part of a design, the syntheses and the local-only analysis."""

    design: Design
    syntheses: list[MixsynDesign]
    analysis: LocalOnlyAnalysis

    @property
    def controllers(self) -> dict[str, control.StateSpace]:
        """Actuator name -> its controller ``e -> v`` as a python-control StateSpace at ``dt = T0``."""
        return {c.name: c.ss for c in self.design.local}


@small_dense_blas
def run_design_local(loaded: LoadedSpec) -> LocalStage:
    """design-local: controllers, local-only analysis, and the /local part of a design."""
    spec = loaded.spec
    syntheses = design_local_controllers(spec)
    local = tuple(to_local_controller(a.name, d, spec) for a, d in zip(spec.actuators, syntheses))
    analysis = local_only_analysis(spec, local)
    loop = analysis.loop
    design = Design(
        plant_name=spec.name, plant_sha256=loaded.sha256, plant_text=loaded.text,
        plant_json=spec.model_dump_json(), local=local,
        local_closed_loop={"A0": loop.A0, "B0": loop.B0, "C0": loop.C0},
    )
    return LocalStage(design, syntheses, analysis)


