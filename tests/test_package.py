"""The installed package is complete: the wheel ships the problem files and contenders, and works outside the checkout.

One wheel is built (``pip wheel . --no-deps --no-build-isolation``) and
installed into a fresh virtual environment whose only other packages are
those of the running one (reached through a path entry, so that the editable
install of the checkout is *not* visible); the commands then run from a
directory outside the source tree.  The files in the wheel are compared
byte for byte with the checkout's ``problems/`` and ``solvers/``, the source
of truth.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_PROBLEMS = [p for g in ("thesis", "generated") for p in sorted((ROOT / "problems" / g).glob("*.toml"))]
SHIPPED_SOLVERS = sorted((ROOT / "solvers").glob("*.py"))


def test_the_package_data_links_are_the_checkout_folders():
    from optformation.commands.bench import default_solvers_dir
    from optformation.problem import examples_dir, find_example, list_examples

    assert examples_dir().resolve() == (ROOT / "problems").resolve()
    assert default_solvers_dir().resolve() == (ROOT / "solvers").resolve()
    assert [p.name for p in list_examples()] == [p.name for p in SHIPPED_PROBLEMS]
    assert find_example("ch2-example3").resolve() == (ROOT / "problems" / "thesis" / "ch2-example3.toml").resolve()
    assert find_example("ch2-example3.toml") == find_example("ch2-example3")
    assert find_example("no-such-example") is None and find_example("../pyproject") is None


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = tmp_path_factory.mktemp("src")
    # build from a copy: the build must not leave build/ or *.egg-info in the checkout
    src = build / "optformation-src"
    shutil.copytree(ROOT, src, symlinks=True,
                    ignore=shutil.ignore_patterns(".git", "__pycache__", "*.egg-info", "build", "dist",
                                                  "optformation-out", ".hypothesis", ".pytest_cache", "notebooks",
                                                  "docs", "site"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "-w", str(out), "--no-deps",
                        "--no-build-isolation", "-q"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = out.glob("optformation-*.whl")
    return whl


def test_the_wheel_ships_the_problem_files_and_contenders_unchanged(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for src in SHIPPED_PROBLEMS:
            member = f"optformation/data/problems/{src.parent.name}/{src.name}"
            assert member in names, member
            assert z.read(member) == src.read_bytes()
        for src in SHIPPED_SOLVERS:
            member = f"optformation/data/solvers/{src.name}"
            assert member in names, member
            assert z.read(member) == src.read_bytes()
        entry = next(n for n in names if n.endswith("entry_points.txt"))
        assert "optformation = optformation.cli:main" in z.read(entry).decode()
        # every module of the package is in it (the commands, the drivers, the new private helpers)
        for mod in ("optformation/cli.py", "optformation/_io.py", "optformation/commands/examples.py",
                    "optformation/runs/formation.py", "optformation/problem.py"):
            assert mod in names


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    env = tmp_path_factory.mktemp("venv") / "v"
    venv.EnvBuilder(with_pip=False).create(env)
    py = env / "bin" / "python"
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    # the running environment's packages (numpy, scipy, casadi, ...) as a plain path entry: its .pth files,
    # hence the editable install of the checkout, are not processed
    ours = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    (purelib / "_running_env.pth").write_text("\n".join(dict.fromkeys(ours)) + "\n")
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return env


def _run(env: Path, *args, cwd: Path, timeout=240):
    exe = env / "bin" / "optformation"
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env=clean)


def test_the_installed_package_runs_a_shipped_example_outside_the_checkout(installed, tmp_path):
    where = subprocess.run([str(installed / "bin" / "python"), "-c", "import optformation; print(optformation.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, check=True).stdout.strip()
    assert Path(where).resolve().is_relative_to(installed.resolve()), where  # the wheel's copy, not the checkout

    r = _run(installed, "examples", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for src in SHIPPED_PROBLEMS:
        assert src.stem in r.stdout

    r = _run(installed, "run", "ch5-example2-F1", "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["problem"] == "ch5-example2-F1" and result["converged"] is True

    r = _run(installed, "examples", "--copy", tmp_path / "mine", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for src in SHIPPED_PROBLEMS:
        assert (tmp_path / "mine" / "problems" / src.parent.name / src.name).read_bytes() == src.read_bytes()
    assert sorted(p.name for p in (tmp_path / "mine" / "solvers").glob("*.py")) == [p.name for p in SHIPPED_SOLVERS]


def test_the_installed_bench_uses_the_shipped_contenders_and_adds_yours(installed, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    shutil.copy(ROOT / "solvers" / "mapping_exact.py", mine)  # the same file as a shipped one: not run twice
    (mine / "mapping_identity.py").write_text(
        'import numpy as np\nTASK = "mapping"\nNAME = "identity"\ndef solve(p, f, seed):\n    return np.arange(len(p))\n')
    r = _run(installed, "bench", "--quick", "--task", "mapping", "--solvers", mine, "--out", tmp_path / "b",
             "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    import csv

    with open(tmp_path / "b" / "bench-mapping.csv") as fh:
        rows = list(csv.DictReader(fh))
    names = {row["contender"] for row in rows}
    shipped = set()
    for src in SHIPPED_SOLVERS:
        text = src.read_text()
        if 'TASK = "mapping"' in text:
            shipped.add(text.split('NAME = "')[1].split('"')[0])
    assert names == shipped | {"identity"}
    per_instance = {}
    for row in rows:
        per_instance.setdefault(row["instance"], []).append(row["contender"])
    assert all(len(v) == len(set(v)) for v in per_instance.values())  # the copied exact file ran once
