"""The CMSIS-DSP target on a Cortex-M4F under QEMU, against CMSIS-DSP compiled from its sources.

``codegen --target cmsis``'s header for the rig's default design is
compiled with arm-none-eabi-gcc for the Cortex-M4F together with CMSIS-DSP's
own ``arm_biquad_cascade_df2T_f32.c`` and ``..._init_f32.c`` from the source
distribution of the ``cmsisdsp`` package (the version installed; .ci/run
downloads it into .cache/cmsisdsp with pip).  That distribution does not ship
CMSIS-Core, so the sources are compiled with ``__GNUC_PYTHON__``, its switch
that removes the CMSIS-Core dependency: the portable C code path of the
filter, not the DSP-extension intrinsics.  The program (tests/c/cmsis_qemu.c,
with examples/embedded/cortex-m's start-up code and memory map) steps every
controller once per sample over a seeded input; its outputs must equal
``scipy.signal.sosfilt`` on the design's float32-rounded sections within the
float32 bound float_safety.json states for the sections (the same agreement
test as the plain C target's replay, examples/embedded/cortex-m/check.py).

Skipped without the tools or the source distribution outside CI (CI=true:
failed).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
CORTEX_M = ROOT / "examples" / "embedded" / "cortex-m"
PROGRAM = ROOT / "tests" / "c" / "cmsis_qemu.c"
ARCH = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
WARN = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion", "-Wfloat-conversion"]
CMSIS_SOURCES = ("arm_biquad_cascade_df2T_f32.c", "arm_biquad_cascade_df2T_init_f32.c")
N_SAMPLES = 300

pytestmark = pytest.mark.slow


def _skip_or_fail(message: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(message)
    pytest.skip(message)


def cmsis_dsp_sources(tmp: Path) -> Path:
    """The unpacked source distribution of the installed cmsisdsp (MAGLEVCTL_CMSIS_SDIST or .cache/cmsisdsp)."""
    import tarfile
    from importlib.metadata import version

    name = f"cmsisdsp-{version('cmsisdsp')}"
    sdist = Path(os.environ.get("MAGLEVCTL_CMSIS_SDIST", ROOT / ".cache" / "cmsisdsp" / f"{name}.tar.gz"))
    if not sdist.is_file():
        _skip_or_fail(f"no {sdist} (python -m pip download --no-deps --no-binary :all: --no-build-isolation "
                      f"{name.replace('-', '==')} -d {sdist.parent})")
    with tarfile.open(sdist) as tar:
        members = [m for m in tar.getmembers() if m.name.startswith(f"{name}/Include/")
                   or m.name.startswith(f"{name}/PrivateInclude/")
                   or m.name in {f"{name}/Source/FilteringFunctions/{s}" for s in CMSIS_SOURCES}]
        tar.extractall(tmp, members=members, filter="data")
    return tmp / name


def test_cmsis_target_on_the_cortex_m4f(paper_design, tmp_path):
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            _skip_or_fail(f"missing {tool} (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    from scipy.signal import sosfilt

    from maglevctl.certify.float_safety import round_float32
    from maglevctl.export.render import GateResult, controller_sos, render, write_output_files
    from maglevctl.io.design_h5 import read_design

    src = cmsis_dsp_sources(tmp_path / "cmsis")
    design = read_design(paper_design)
    res = render(design, "cmsis", "ab" * 32, GateResult(True, None, "0" * 64, "certified: test build"))
    gen = tmp_path / "gen"
    write_output_files(gen, res.files)
    p, P = res.prefix, res.prefix.upper()
    (gen / "cmsis_unit.h").write_text(
        f'#include "{p}_cmsis.h"\n#define N_ACT {P}_CMSIS_N_ACTUATORS\ntypedef {p}_cmsis_local_t ctl_t;\n'
        f"#define ctl_init {p}_cmsis_local_init\n#define ctl_step {p}_cmsis_local_step\n")
    e = np.random.default_rng(7).uniform(-1.5, 1.5, N_SAMPLES).astype(np.float32)
    (gen / "cmsis_input.h").write_text(
        f"#define INPUT_N {N_SAMPLES}\nstatic const float32_t input_e[INPUT_N] = {{\n"
        + ",\n".join(f"    {float(x).hex()}f" for x in e) + "\n};\n")
    build = tmp_path / "build"
    build.mkdir()
    cc = ["arm-none-eabi-gcc", *ARCH, "-O2", "-ffunction-sections", "-fdata-sections"]
    inc = [f"-I{gen}", f"-I{CORTEX_M}", f"-I{src / 'Include'}", f"-I{src / 'PrivateInclude'}", "-D__GNUC_PYTHON__"]
    objects = []
    for name, flags in [*((src / "Source" / "FilteringFunctions" / s, ["-std=c99"]) for s in CMSIS_SOURCES),
                        (PROGRAM, WARN), (CORTEX_M / "startup.c", WARN)]:
        obj = build / (Path(name).stem + ".o")
        done = subprocess.run([*cc, *flags, *inc, "-c", str(name), "-o", str(obj)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        objects.append(str(obj))
    elf = build / "program.elf"
    subprocess.run([*cc, "-nostdlib", "-nostartfiles", "-Wl,--gc-sections", "-T", str(CORTEX_M / "link.ld"),
                    *objects, "-lc", "-lgcc", "-o", str(elf)], check=True, capture_output=True, text=True)
    out = build / "qemu.out"
    subprocess.run(["timeout", "60", "qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-display", "none",
                    "-monitor", "none", "-serial", "null", "-chardev", f"file,id=semihosting,path={out}",
                    "-semihosting-config", "enable=on,target=native,chardev=semihosting", "-kernel", str(elf)],
                   check=True, capture_output=True, text=True)
    lines = out.read_text().splitlines()
    assert lines[-1] == "END" and len(lines) == N_SAMPLES + 1
    got = np.array([[int(h, 16) for h in line.split()] for line in lines[:-1]], dtype=np.uint32).view(np.float32)
    got = got.astype(float)
    safety = json.loads(res.files["float_safety.json"])["float_safety"]["arithmetic_error"]["local"]
    for a, c in enumerate(design.local):
        sos = round_float32(controller_sos(c))
        ref = sosfilt(np.column_stack([sos[:, :3], np.ones(len(sos)), sos[:, 3:]]), e.astype(float))
        bound = safety[a]["sos_f"]["gain"] * float(np.max(np.abs(e)))
        assert np.max(np.abs(got[:, a] - ref)) <= bound, (c.name, np.max(np.abs(got[:, a] - ref)), bound)
        assert np.max(np.abs(ref)) > 1.0  # the controllers were driven, not idle
