"""The ``optformation run`` command and the progress helper."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from optformation import cli, registry
from optformation.commands import run as runner
from optformation.problem import load_problem
from optformation.progress import is_enabled, progress

ROOT = Path(__file__).resolve().parents[1]
CH2 = ROOT / "problems" / "thesis" / "ch2-example1.toml"
CH5 = ROOT / "problems" / "thesis" / "ch5-example2-F1.toml"


def _run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "optformation", "run", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=120,
    )


@pytest.mark.parametrize(
    "mutation,key",
    [
        (("\nzeta = 0.3\n", "\nzeta = 7\n"), "method.zeta"),
        (("a = [5, 6, 4, 6, 7]", "a = [5, 6, -4, 6, 7]"), "agents.a[2]"),
        (("[stop]", "[stop]\npatience = 4"), "stop.patience"),
        (("initial = [3, 1, 2, 5, 4]", "initial = [3, 1, 2, 5, 5]"), "mapping.initial"),
    ],
)
def test_bad_file_is_one_line_and_status_2(tmp_path, mutation, key):
    bad = tmp_path / "bad.toml"
    old, new = mutation
    text = CH2.read_text()
    assert old in text
    bad.write_text(text.replace(old, new, 1))
    r = _run_cli(bad, "--out", tmp_path / "out")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(bad) in lines[0] and f"[{key}]" in lines[0]
    assert not (tmp_path / "out").exists()


def test_syntax_error_and_missing_file(tmp_path):
    bad = tmp_path / "syntax.toml"
    bad.write_text("[problem]\nname = \"x\"\nkind = \n")
    r = _run_cli(bad)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "line 3" in r.stderr and str(bad) in r.stderr
    r = _run_cli(tmp_path / "nope.toml")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "no such file" in r.stderr


def test_bad_override_and_method_are_status_2(tmp_path):
    r = _run_cli(CH2, "--set", "method.zeta", "--out", tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--set" in r.stderr
    r = _run_cli(CH2, "--set", "method.zeta=2", "--out", tmp_path)
    assert r.returncode == 2 and "[method.zeta]" in r.stderr
    r = _run_cli(CH2, "--method", "nlp", "--out", tmp_path)
    assert r.returncode == 2 and "[method.name]" in r.stderr


# ---------------------------------------------------------------------------
# dispatch, in process, with a stand-in runner
# ---------------------------------------------------------------------------

FAKE = '''
import json
CALLS = []

def run_problem(problem, out_dir, *, progress, animate):
    CALLS.append(dict(problem=problem, out_dir=out_dir, progress=progress, animate=animate))
    summary = {"name": problem.name, "steps": 12, "final_error": 0.5, "collided": problem.seed == 7,
               "arr": [1, 2, 3]}
    if problem.seed != 3:
        (out_dir / "result.json").write_text(json.dumps(summary))
    (out_dir / "figure.png").write_bytes(b"png")
    return summary
'''


@pytest.fixture
def fake_runner(tmp_path, monkeypatch):
    mod_dir = tmp_path / "mods"
    mod_dir.mkdir()
    (mod_dir / "fake_runner_mod.py").write_text(textwrap.dedent(FAKE))
    monkeypatch.syspath_prepend(str(mod_dir))
    sys.modules.pop("fake_runner_mod", None)
    monkeypatch.setitem(registry.TABLES["driver"], "formation", "fake_runner_mod")
    monkeypatch.setitem(registry.TABLES["driver"], "special_formation", "fake_runner_mod")
    import fake_runner_mod

    yield fake_runner_mod
    sys.modules.pop("fake_runner_mod", None)


def test_run_dispatches_and_prints(fake_runner, tmp_path, capsys):
    out = tmp_path / "o"
    rc = cli.main(["run", str(CH2), "--out", str(out), "--set", "method.zeta=0.25", "--animate"])
    assert rc == 0
    (call,) = fake_runner.CALLS
    assert call["problem"].name == "ch2-example1" and call["problem"].method.zeta == 0.25
    assert call["out_dir"] == out and call["animate"] is True
    assert call["progress"] is True
    assert json.loads((out / "result.json").read_text())["steps"] == 12
    effective = load_problem(out / "problem.toml")
    assert effective == call["problem"]
    printed = capsys.readouterr().out
    assert "ch2-example1" in printed and "steps: 12" in printed and "final_error: 0.5" in printed
    assert str(out / "result.json") in printed and str(out / "figure.png") in printed


def test_quiet_and_method_switch(fake_runner, tmp_path, capsys):
    rc = cli.main(["run", str(CH5), "--out", str(tmp_path / "q"), "--quiet", "--method", "nlp"])
    assert rc == 0
    (call,) = fake_runner.CALLS
    assert call["progress"] is False and call["animate"] is False
    assert call["problem"].method_name == "nlp"
    # the thesis's mapping (Algorithm 10's random mapping) does not follow the switch to the NLP
    assert call["problem"].mapping.name == "exact"
    assert capsys.readouterr().out == ""


def test_collision_exits_3(fake_runner, tmp_path, capsys):
    rc = cli.main(["run", str(CH2), "--out", str(tmp_path / "c"), "--set", "problem.seed=7"])
    assert rc == runner.EXIT_COLLIDED == 3
    assert "collision" in capsys.readouterr().err


def test_result_json_written_when_runner_does_not(fake_runner, tmp_path):
    out = tmp_path / "r"
    assert cli.main(["run", str(CH2), "--out", str(out), "--quiet", "--set", "problem.seed=3"]) == 0
    data = json.loads((out / "result.json").read_text())
    assert data["name"] == "ch2-example1" and data["arr"] == [1, 2, 3] and data["collided"] is False


def test_default_out_dir(fake_runner, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", str(CH2), "--quiet"]) == 0
    assert (tmp_path / "optformation-out" / "ch2-example1" / "result.json").exists()


def test_missing_dependency_is_one_line(monkeypatch, tmp_path, capsys):
    # a driver whose module needs a package that is not installed: one line naming the package, status 2
    mod_dir = tmp_path / "mods"
    mod_dir.mkdir()
    (mod_dir / "needs_missing_pkg.py").write_text("import no_such_package_xyz\n")
    monkeypatch.syspath_prepend(str(mod_dir))
    monkeypatch.setitem(registry.TABLES["driver"], "formation", "needs_missing_pkg")
    rc = cli.main(["run", str(CH2), "--out", str(tmp_path / "u")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no_such_package_xyz" in err[0] and "pip install" in err[0]


def test_collided_contract():
    assert runner.collided({"collided": True})
    assert not runner.collided({"collided": False, "steps": 3})
    assert runner.collided({"n_collisions": 2})
    assert not runner.collided({"n_collisions": 0})
    assert not runner.collided({})


def test_every_problem_kind_has_a_driver():
    from optformation.problem import KINDS

    assert set(registry.names("driver")) == set(KINDS)
    for kind in KINDS:
        mod = registry.get("driver", kind)
        assert callable(mod.run_problem) and callable(mod.solve)


# ---------------------------------------------------------------------------
# progress helper
# ---------------------------------------------------------------------------

class _TTY(io.StringIO):
    def isatty(self):
        return True


def test_progress_silent_when_disabled_or_not_a_terminal():
    buf = io.StringIO()
    assert list(progress(range(3), enabled=False, file=buf)) == [0, 1, 2]
    assert list(progress(range(3), enabled=True, file=buf)) == [0, 1, 2]
    assert buf.getvalue() == ""
    assert not is_enabled(True, buf) and not is_enabled(False, _TTY())
    assert is_enabled(True, _TTY())


def test_progress_shows_on_a_terminal():
    tty = _TTY()
    with progress(total=4, enabled=True, file=tty, delay=0, desc="solving", leave=True, mininterval=0) as bar:
        for _ in range(4):
            bar.update(1)
    assert "solving" in tty.getvalue() and "4/4" in tty.getvalue()
    tty2 = _TTY()
    with progress(total=4, enabled=False, file=tty2, delay=0) as bar:
        bar.update(4)
        bar.set_postfix(error=1.0)
    assert tty2.getvalue() == ""
