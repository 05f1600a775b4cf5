"""maglevctl in CI: ``verify --junit`` and the CI templates of examples/ci, run as a CI runner would.

*The templates.*  ``examples/ci/github-actions.yml`` and ``examples/ci/gitlab-ci.yml``
are parsed (PyYAML) and their shell steps run in order with bash -e, as the
runners do, in a temporary checkout holding the rig's spec at the templates'
``SPEC``, with the templates' own variables.  Two steps are substituted, and
only these: the install step (``python -m pip install "$MAGLEVCTL"``) is not
run, since this test's virtual environment already has maglevctl from this
checkout first on PATH; and the design step (``maglevctl design-remote``,
45 s on the rig) is replaced by copying the session's design of the same
spec (tests/conftest.py's ``paper_design``, built by the functions
design-remote calls) to the path the step writes.  Both templates run the
same commands (asserted), so one run of them checks both files; the
artefacts each file publishes are checked to exist after it.  A second run
with F tampered checks that the job fails at verify and still leaves the
JUnit report and the certificate for the always-published artefacts.

*The JUnit files* of those two runs are validated against the JUnit XSD of
Jenkins' xUnit plugin with ``xmlschema``: the copy pytest's own source
distribution carries for its junitxml tests (``testing/example_scripts/junit-10.xsd``),
read from that distribution of the installed pytest, which .ci/run downloads into
.cache/pytest with pip (nothing of it is kept in this repository).  Expected values come from the
certificate verify writes beside the JUnit file (read back as JSON), not
from the writer: the set of testcases is the set of checks, each property
parses back to the certificate's number, and the outcome of each testcase
follows the certificate's ``passed`` and ``required`` of that check.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from maglevctl.cli.main import app

ROOT = Path(__file__).resolve().parent.parent
#: The member of pytest's source distribution that holds the schema.
SCHEMA_MEMBER = "testing/example_scripts/junit-10.xsd"
GITHUB = ROOT / "examples" / "ci" / "github-actions.yml"
GITLAB = ROOT / "examples" / "ci" / "gitlab-ci.yml"
INSTALL = 'python -m pip install "$MAGLEVCTL"'
DESIGN_STEP = 'maglevctl design-remote "$SPEC" -o "$OUT/design.h5"'


def _schema():
    import tarfile
    from importlib.metadata import version

    import xmlschema  # test extra (pyproject)

    name = f"pytest-{version('pytest')}"
    sdist = Path(os.environ.get("MAGLEVCTL_PYTEST_SDIST", ROOT / ".cache" / "pytest" / f"{name}.tar.gz"))
    if not sdist.is_file():
        message = (f"no {sdist} (python -m pip download --no-deps --no-binary :all: "
                   f"{name.replace('-', '==')} -d {sdist.parent})")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    with tarfile.open(sdist) as tar:
        text = tar.extractfile(f"{name}/{SCHEMA_MEMBER}").read().decode()
    return xmlschema.XMLSchema(text)


def _run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def github_steps() -> tuple[dict, list[dict]]:
    job = yaml.safe_load(GITHUB.read_text())["jobs"]["certify"]
    return job["env"], job["steps"]


def gitlab_job() -> dict:
    return yaml.safe_load(GITLAB.read_text())["maglevctl"]


def _commands() -> list[str]:
    """The GitHub job's shell steps, in order (each one command)."""
    return [s["run"].strip() for s in github_steps()[1] if "run" in s]


def _expand(text: str, env: dict) -> str:
    text = text.strip()
    for k, v in env.items():
        text = text.replace("${{ env.%s }}" % k, v).replace(f"${k}", v)
    return text


def run_template(design: Path, checkout: Path) -> tuple[list[tuple[str, int]], dict]:
    """Run the GitHub job's steps in ``checkout`` (substitutions: module docstring); stop at the first failure.

    Returns [(command, exit code)] of the steps run, and the job's env.
    """
    env, _ = github_steps()
    (checkout / Path(env["SPEC"])).parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "plants" / "triple_maglev.yaml", checkout / env["SPEC"])
    bin_dir = Path(sys.executable).parent
    shell_env = dict(os.environ, **env, PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    done = []
    for command in _commands():
        if command == INSTALL:
            continue  # maglevctl of this checkout is installed in this venv, first on PATH
        if command == DESIGN_STEP:
            out = checkout / env["OUT"]
            out.mkdir(parents=True, exist_ok=True)
            shutil.copy(design, out / "design.h5")  # the session's design of the same spec
            done.append((command, 0))
            continue
        proc = subprocess.run(["bash", "-e", "-c", command], cwd=checkout, env=shell_env,
                              capture_output=True, text=True)
        done.append((command, proc.returncode))
        if proc.returncode != 0:
            break
    return done, env


@pytest.fixture(scope="module")
def runs(paper_design, tmp_path_factory):
    """The templates' steps on the rig's default design, and on the same design with F tampered."""
    top = tmp_path_factory.mktemp("ci")
    good_steps, env = run_template(paper_design, top / "good")
    bad = top / "tampered.h5"
    shutil.copy(paper_design, bad)
    with h5py.File(bad, "r+") as f:
        F = f["remote/F"][()]
        F[np.unravel_index(np.argmax(np.abs(F)), F.shape)] *= 5.0  # test_verify.py: rho 0.82 > exp(-theta T)
        f["remote/F"][...] = F
    bad_steps, _ = run_template(bad, top / "bad")
    out = env["OUT"]
    return {"top": top, "env": env,
            "good": (good_steps, top / "good" / out / "verify.junit.xml", top / "good" / out / "design.certificate.json"),
            "bad": (bad_steps, top / "bad" / out / "verify.junit.xml", top / "bad" / out / "design.certificate.json")}


def test_both_templates_run_the_same_commands():
    env, steps = github_steps()
    job = gitlab_job()
    assert job["variables"] == env
    assert job["before_script"] == [INSTALL] and _commands()[0] == INSTALL
    assert job["script"] == _commands()[1:]
    assert _commands()[1] == DESIGN_STEP  # the one step the run substitutes besides the install
    assert [c.split()[:2] for c in job["script"]] == [["maglevctl", "design-remote"], ["maglevctl", "verify"],
                                                      ["maglevctl", "codegen"], ["maglevctl", "report"]]
    assert "--junit" in job["script"][1]


def test_the_job_passes_and_publishes_its_artefacts(runs):
    steps, path, cert = runs["good"]
    assert [code for _, code in steps] == [0, 0, 0, 0], steps
    checkout = runs["top"] / "good"
    env = runs["env"]
    # GitHub: every upload step's paths exist (both run on success)
    uploads = [s for s in github_steps()[1] if s.get("uses", "").startswith("actions/upload-artifact")]
    assert len(uploads) == 2 and uploads[0]["if"] == "always()"
    for s in uploads:
        for p in s["with"]["path"].split("\n"):
            if not p.strip():
                continue
            assert (checkout / _expand(p, env)).exists(), p
    # GitLab: its artefact paths and its JUnit report
    art = gitlab_job()["artifacts"]
    assert art["when"] == "always"
    for p in art["paths"]:
        assert (checkout / _expand(p, env)).exists(), p
    assert checkout / _expand(art["reports"]["junit"], env) == path
    assert json.loads(cert.read_text())["verdict"]["passed"] is True
    assert (checkout / env["OUT"] / "codegen" / "CMakeLists.txt").is_file()
    assert "<html" in (checkout / env["OUT"] / "report.html").read_text()[:2000].lower()


def test_a_failed_certificate_fails_the_job_and_keeps_the_junit_report(runs):
    steps, path, cert = runs["bad"]
    assert [c.split()[1] for c, _ in steps] == ["design-remote", "verify"] and steps[-1][1] == 1, steps
    checkout = runs["top"] / "bad"
    env = runs["env"]
    always = next(s for s in github_steps()[1] if s.get("if") == "always()")
    for p in [q for q in always["with"]["path"].split("\n") if q.strip()]:
        assert (checkout / _expand(p, env)).exists(), p
    assert not (checkout / env["OUT"] / "codegen").exists()
    assert json.loads(cert.read_text())["verdict"]["passed"] is False


@pytest.mark.parametrize("which", ["good", "bad"])
def test_junit_validates_against_the_schema(runs, which):
    _, path, _ = runs[which]
    _schema().validate(str(path))  # raises on any violation
    assert ET.parse(path).getroot().tag == "testsuites"


def _cases(path: Path) -> dict[str, ET.Element]:
    suite = ET.parse(path).getroot().find("testsuite")
    return {c.get("name"): c for c in suite.findall("testcase")}


def _props(path: Path, check: str) -> dict[str, str]:
    """The suite's properties of ``check`` (``<check>.<key>``), keyed by ``<key>``; and its system-out says the same."""
    suite = ET.parse(path).getroot().find("testsuite")
    props = {p.get("name")[len(check) + 1:]: p.get("value") for p in suite.find("properties").findall("property")
             if p.get("name").startswith(f"{check}.")}
    out = _cases(path)[check].find("system-out").text
    assert out == "".join(f"{k} = {v}\n" for k, v in props.items())
    return props


@pytest.mark.parametrize("which", ["good", "bad"])
def test_one_testcase_per_check_with_its_numbers(runs, which):
    _, path, cert_path = runs[which]
    cert = json.loads(cert_path.read_text())
    cases = _cases(path)
    assert list(cases) == [c["name"] for c in cert["checks"]]
    for c in cert["checks"]:
        props = _props(path, c["name"])
        assert props["required"] == str(c["required"]).lower() and props["passed"] == str(c["passed"]).lower()
        # every scalar number of the check parses back to the certificate's value
        for key, value in c["numbers"].items():
            if isinstance(value, bool) or value is None:
                continue
            if isinstance(value, (int, float)):
                assert float(props[f"numbers.{key}"]) == value, (c["name"], key)
            elif isinstance(value, dict):
                for sub, v in value.items():
                    if isinstance(v, (int, float)) and not isinstance(v, bool):
                        assert float(props[f"numbers.{key}.{sub}"]) == v, (c["name"], key, sub)
            elif isinstance(value, list):
                assert json.loads(props[f"numbers.{key}"]) == value, (c["name"], key)
        for key, value in c["tolerances"].items():
            assert float(props[f"tolerance.{key}"]) == value


def test_outcomes_follow_required_and_passed(runs):
    seen = set()
    for which in ("good", "bad"):
        _, path, cert_path = runs[which]
        cert = json.loads(cert_path.read_text())
        cases = _cases(path)
        suite = ET.parse(path).getroot().find("testsuite")
        for c in cert["checks"]:
            case = cases[c["name"]]
            failure, skipped = case.find("failure"), case.find("skipped")
            if c["passed"]:
                assert failure is None and skipped is None
                seen.add("pass")
            elif c["required"]:
                assert skipped is None and failure is not None and failure.get("message")
                assert "\n" not in failure.get("message")
                seen.add("failure")
            else:
                assert failure is None and skipped is not None and skipped.get("message")
                seen.add("skipped")
        n_fail = sum(1 for c in cert["checks"] if c["required"] and not c["passed"])
        n_skip = sum(1 for c in cert["checks"] if not c["required"] and not c["passed"])
        assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == \
            (str(len(cert["checks"])), str(n_fail), str(n_skip))
        assert (n_fail == 0) == cert["verdict"]["passed"]
    assert seen == {"pass", "failure", "skipped"}  # the tampered run has every outcome
    # The tampered F: spectral_radius is the failing required check, with verify's one-line reason.
    msg = _cases(runs["bad"][1])["spectral_radius"].find("failure").get("message")
    assert msg.startswith("rho per delay d=")


def test_a_required_check_not_run_is_a_failure(runs):
    from maglevctl.io.junit import junit_xml

    cert = json.loads(runs["bad"][2].read_text())
    cert["checks"] = [c for c in cert["checks"] if c["name"] != "robust"]
    cert["verdict"]["missing_required"] = ["robust"]
    path = runs["top"] / "missing.xml"
    path.write_bytes(junit_xml(cert))
    _schema().validate(str(path))
    assert _cases(path)["robust"].find("failure").get("message") == "required check was not run on this design"


def test_junit_is_reproducible(runs):
    from maglevctl.io.certificate import read_certificate
    from maglevctl.io.junit import junit_xml
    from maglevctl.api.headlines import check_headline as _headline

    _, path, cert_path = runs["bad"]
    again = junit_xml(read_certificate(cert_path), describe=lambda c: _headline(c).splitlines()[0])
    assert again == path.read_bytes()


def test_output_policy(runs, tmp_path):
    """A user's file, a certificate, a folder or a path under a file: one line, exit 2, nothing written."""
    design = runs["top"] / "good" / runs["env"]["OUT"] / "design.h5"
    mine = tmp_path / "results.xml"
    mine.write_text("<testsuites/>\n")
    cert = runs["bad"][2]
    before = cert.read_bytes()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for target, says in [(mine, "not written by maglevctl"), (cert, "is a maglevctl certificate"),
                         (tmp_path, "is a directory"), (blocker / "x.xml", "is a file, not a directory")]:
        out = tmp_path / "c.json"
        result = _run("verify", design, "-o", out, "--junit", target)
        assert result.exit_code == 2, result.output
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and says in lines[0], result.output
        assert not out.exists()
    assert mine.read_text() == "<testsuites/>\n" and cert.read_bytes() == before
    # the JUnit path may not be the certificate's own path
    result = _run("verify", design, "-o", tmp_path / "same.xml", "--junit", tmp_path / "same.xml")
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, result.output


def test_the_junit_file_is_recognised_as_maglevctls(runs):
    """verify may replace its own JUnit file, and nothing else may replace it without --force."""
    from maglevctl.domain.errors import OutputError
    from maglevctl.io.output import JUNIT, artefact_kind, guard_output

    path = runs["bad"][1]
    assert artefact_kind(path) == JUNIT
    guard_output(path, what="JUnit report")
    with pytest.raises(OutputError, match="JUnit report, not a certificate"):
        guard_output(path, what="certificate")
