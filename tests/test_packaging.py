"""Packaging stays in step: pyproject.toml, environment.yml, .ci/run and reports/.

Everything is located from this file, never from the working directory.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# pip requirement, as "name" or "name[extra,...]" (normalised) -> the conda-forge packages that
# stand for it, each with the pip bound, where they differ from (name,).  A requirement with
# extras needs an entry: conda has no extras, so what an extra pulls in must be named.
# conda-forge's dask is a metapackage that already depends on distributed; listing distributed
# too says what we use and bounds it (dask and distributed release in lockstep).
CONDA_PACKAGES: dict[str, tuple[str, ...]] = {
    "dask[distributed]": ("dask", "distributed"),
}

# pyproject extras that environment.yml does not install as such (see the comment at its top):
# their packages are listed there only where the `test` extra has them too.
EXTRAS_NOT_IN_CONDA = {"dask"}

_REQUIREMENT = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*?)\s*$")


def _normalise_name(name: str) -> str:
    """PEP 503 normalised project name (conda names are lower-case with dashes too)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_requirement(text: str) -> tuple[str, str]:
    """Split ``"name[extra] >=1.2, <3"`` into ``("name", ">=1.2,<3")``.

    The specifier is returned without spaces and with its clauses sorted, so equal bounds
    compare equal however they are written.  Environment markers are not supported.
    """
    if ";" in text:
        raise ValueError(f"environment markers are not supported here: {text!r}")
    match = _REQUIREMENT.match(text)
    if match is None:
        raise ValueError(f"cannot parse requirement {text!r}")
    name, _extras, spec = match.groups()
    clauses = sorted(c.replace(" ", "") for c in spec.split(",") if c.strip())
    return _normalise_name(name), ",".join(clauses)


def conda_packages(text: str) -> dict[str, str]:
    """The conda-forge packages (name -> specifier) that stand for the pip requirement ``text``."""
    name, spec = parse_requirement(text)
    extras = sorted(_normalise_name(e) for e in (_REQUIREMENT.match(text).group(2) or "[]")[1:-1].split(",")
                    if e.strip())
    key = f"{name}[{','.join(extras)}]" if extras else name
    if key not in CONDA_PACKAGES and extras:
        raise ValueError(f"{text!r} has extras: say in CONDA_PACKAGES which conda packages stand for {key!r}")
    return {conda: spec for conda in CONDA_PACKAGES.get(key, (name,))}


def _strip_comment(line: str) -> str:
    """Drop a YAML comment: a '#' at the start or after whitespace, outside quotes."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def _unquote(text: str) -> str:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    return text


def parse_environment_yml(text: str) -> dict:
    """Parse the simple subset of YAML that a conda environment file uses.

    Returns ``{"name": str, "channels": [str], "dependencies": [str], "pip": [str]}``:
    top-level ``key: value`` scalars, top-level block lists of scalars, and inside
    ``dependencies`` one nested ``- pip:`` block list.  Anything else raises ValueError,
    so the file cannot silently grow a construct this parser misreads.
    """
    result: dict = {"pip": []}
    key = None  # current top-level list key
    in_pip = False
    pip_indent = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = _strip_comment(raw).rstrip()
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        body = line.strip()
        if "\t" in raw[: len(raw) - len(raw.lstrip())]:
            raise ValueError(f"environment.yml line {lineno}: tab indentation")
        if indent == 0:
            in_pip = False
            if body.startswith("-") or ":" not in body:
                raise ValueError(f"environment.yml line {lineno}: expected 'key:' got {body!r}")
            key, _, value = body.partition(":")
            key = key.strip()
            if value.strip():
                result[key] = _unquote(value)
                key = None
            else:
                result[key] = []
            continue
        if not body.startswith("- ") and body != "-":
            raise ValueError(f"environment.yml line {lineno}: expected a list item, got {body!r}")
        item = body[1:].strip()
        if in_pip and indent > pip_indent:
            result["pip"].append(_unquote(item))
            continue
        in_pip = False
        if key is None:
            raise ValueError(f"environment.yml line {lineno}: list item outside a list")
        if key == "dependencies" and re.fullmatch(r"pip\s*:", item):
            in_pip, pip_indent = True, indent
            continue
        result[key].append(_unquote(item))
    return result


@pytest.fixture(scope="module")
def pyproject() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


@pytest.fixture(scope="module")
def environment() -> dict:
    return parse_environment_yml((ROOT / "environment.yml").read_text(encoding="utf-8"))


def test_parse_requirement():
    assert parse_requirement("dask[distributed] >= 2024.8") == ("dask", ">=2024.8")
    assert parse_requirement("Foo_Bar<3, >=1.2") == ("foo-bar", "<3,>=1.2")
    assert parse_requirement("tqdm") == ("tqdm", "")


def test_conda_packages():
    assert conda_packages("tqdm>=4.66") == {"tqdm": ">=4.66"}
    assert conda_packages("dask[distributed] >= 2024.8") == {"dask": ">=2024.8", "distributed": ">=2024.8"}
    with pytest.raises(ValueError, match="CONDA_PACKAGES"):
        conda_packages("foo[bar]>=1")


def test_parse_environment_yml():
    text = (
        "name: env  # comment\n"
        "channels:\n  - conda-forge\n"
        "dependencies:\n"
        "  - python=3.11\n"
        "  # a comment line\n"
        "  - 'numpy >=2.0'\n"
        "  - pip\n"
        "  - pip:\n"
        "      - -e .\n"
        "  - tqdm>=4\n"
    )
    env = parse_environment_yml(text)
    assert env == {
        "name": "env",
        "channels": ["conda-forge"],
        "dependencies": ["python=3.11", "numpy >=2.0", "pip", "tqdm>=4"],
        "pip": ["-e ."],
    }
    with pytest.raises(ValueError, match="line 2"):
        parse_environment_yml("dependencies:\n  numpy: 1\n")


def test_environment_matches_pyproject(pyproject, environment):
    project = pyproject["project"]
    wanted: dict[str, str] = {}
    for text in project["dependencies"] + project["optional-dependencies"]["test"]:
        for name, spec in conda_packages(text).items():
            assert wanted.get(name, spec) == spec, f"pyproject.toml bounds {name!r} twice, differently"
            wanted[name] = spec

    listed: dict[str, str] = {}
    for text in environment["dependencies"]:
        if text in ("pip",) or text.startswith("python="):
            continue
        name, spec = parse_requirement(text)
        assert name not in listed, f"environment.yml lists {name!r} twice"
        listed[name] = spec

    left_out = {
        name: (extra, spec)
        for extra in EXTRAS_NOT_IN_CONDA
        for text in project["optional-dependencies"].get(extra, [])
        for name, spec in conda_packages(text).items()
    }

    problems = [
        f"{name}: the {extra!r} extra has {spec!r}, the 'test' extra {wanted[name]!r}"
        for name, (extra, spec) in sorted(left_out.items())
        if name in wanted and wanted[name] != spec
    ]
    for name in sorted(wanted.keys() | listed.keys()):
        if name not in listed:
            problems.append(f"{name}: in pyproject.toml ({wanted[name] or 'no bound'}), missing from environment.yml")
        elif name in left_out and name not in wanted:
            problems.append(
                f"{name}: in environment.yml, but the {left_out[name][0]!r} extra is deliberately left out "
                "of it (EXTRAS_NOT_IN_CONDA)"
            )
        elif name not in wanted:
            problems.append(f"{name}: in environment.yml ({listed[name] or 'no bound'}), not in pyproject.toml")
        elif wanted[name] != listed[name]:
            problems.append(f"{name}: pyproject.toml has {wanted[name]!r}, environment.yml has {listed[name]!r}")
    assert not problems, "environment.yml out of step with pyproject.toml:\n" + "\n".join(problems)


def test_environment_header(pyproject, environment):
    assert environment["name"] == "topomod"
    assert environment["channels"] == ["conda-forge"]
    assert "pip" in environment["dependencies"]
    assert environment["pip"] == ["-e ."]
    python = [d for d in environment["dependencies"] if d.startswith("python=")]
    assert python == ["python=3.11"], python
    assert pyproject["project"]["requires-python"] == ">=3.11"


def test_extras_left_out_of_conda_are_extras(pyproject):
    extras = pyproject["project"]["optional-dependencies"]
    assert EXTRAS_NOT_IN_CONDA <= extras.keys(), "EXTRAS_NOT_IN_CONDA names an extra that pyproject lacks"
    assert set(extras) == {"test"} | EXTRAS_NOT_IN_CONDA, (
        "a new extra must either join environment.yml (and this test) or EXTRAS_NOT_IN_CONDA"
    )


def test_console_script(pyproject):
    assert pyproject["project"]["scripts"] == {"topomod": "topomod.study.cli:main"}


def test_ci_runs_make_test():
    script = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    lines = [_strip_comment(line).strip() for line in script.splitlines()]
    assert "set -euo pipefail" in lines, ".ci/run must `set -euo pipefail`"
    assert any(re.fullmatch(r"(exec\s+)?make\s+test", line) for line in lines), ".ci/run must call `make test`"


@pytest.mark.skipif(os.name == "nt", reason="no executable bit on Windows")
def test_ci_run_is_executable():
    assert os.access(ROOT / ".ci" / "run", os.X_OK), "chmod +x .ci/run"


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=False)


def test_reports_holds_only_readme_in_git():
    """Tracked files under reports/, plus untracked ones .gitignore would let in, are README.md only."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    top = _git("rev-parse", "--show-toplevel")
    if top.returncode != 0 or Path(top.stdout.strip()).resolve() != ROOT:
        pytest.skip("not a git work tree of this repository")
    listed = _git("ls-files", "-z", "--cached", "--others", "--exclude-standard", "--", "reports")
    assert listed.returncode == 0, listed.stderr
    files = sorted(set(filter(None, listed.stdout.split("\0"))))
    assert files == ["reports/README.md"], f"reports/ must hold only README.md in git, found {files}"


# -- the wheel -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The wheel pip builds from this checkout (in an isolated build environment, setuptools from the index)."""
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        pytest.fail(f"pip wheel failed:\n{proc.stderr[-3000:]}")
    (path,) = out.glob("topomod-*.whl")
    return path


def test_wheel_installs_only_the_topomod_namespace(wheel):
    """Nothing but topomod/ and its dist-info at the top level of site-packages; the seed study and the data it
    names are package data, at the same relative place as in the checkout (study/../data/)."""
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        metadata = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    name, version = wheel.name.split("-")[:2]
    assert {n.split("/")[0] for n in names} == {"topomod", f"{name}-{version}.dist-info"}
    for module in ("topomod/__init__.py", "topomod/__main__.py", "topomod/model/params.py", "topomod/inference/fit.py",
                   "topomod/study/cli.py", "topomod/study/run.py", "topomod/study/report/render.py",
                   "topomod/study/seed.toml", "topomod/data/profile_seed.csv", "topomod/data/README.md"):
        assert module in names, module
    seed = tomllib.loads(_wheel_text(wheel, "topomod/study/seed.toml"))
    for relative in seed["inference"]["data"]["files"]:
        assert os.path.normpath(f"topomod/study/{relative}") in names, relative
    assert not any(n.startswith(("tests/", "benchmarks/", "docs/")) for n in names)
    for field in ("Name: topomod", "License-Expression: MIT", "Author: ", "Classifier: ", "Requires-Python: >=3.11",
                  "Description-Content-Type: text/markdown"):
        assert field in metadata, field


def _wheel_text(wheel, name: str) -> str:
    with zipfile.ZipFile(wheel) as z:
        return z.read(name).decode("utf-8")


@pytest.mark.slow
def test_installed_wheel_runs_the_shipped_seed_study(wheel, tmp_path):
    """The wheel, installed on its own (pip --target, the dependencies of this environment), runs the shipped
    seed study from a folder outside the checkout; the manifest holds the version and no commit (not a
    checkout)."""
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                           str(wheel)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    where = subprocess.run([sys.executable, "-c", "import topomod; print(topomod.__file__)"], cwd=work, env=env,
                           capture_output=True, text=True, timeout=120)
    assert Path(where.stdout.strip()).is_relative_to(site), where.stdout + where.stderr
    study = site / "topomod" / "study" / "seed.toml"
    proc = subprocess.run([sys.executable, "-m", "topomod", "run", str(study), "--fast", "--out", str(work / "rep")],
                          cwd=work, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    manifest = json.loads((work / "rep" / "manifest.json").read_text())
    assert manifest["code"]["commit"] is None and manifest["code"]["version"]
    assert "## Identification of the as-ground modification" in (work / "rep" / "report.md").read_text()
