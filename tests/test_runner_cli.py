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
    monkeypatch.setattr(registry, "_CACHE", {})  # the registry caches modules: this test's fresh one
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


def test_progress_without_a_known_total_is_a_spinner_with_the_limit_and_the_error():
    # a simulation ends when it converges: its bar must not count towards max_steps (53/5000 [00:10<20:58])
    tty = _TTY()
    with progress(enabled=True, file=tty, delay=0, desc="simulating", unit="step", limit=5000, leave=True,
                  mininterval=0) as bar:
        for k in range(3):
            bar.update(1)
            bar.set_postfix(error=f"{1.0 / (k + 1):.3g}")
    text = tty.getvalue()
    final = text.replace("\r", "\n").strip().splitlines()[-1]
    assert "3 steps (limit 5000)" in final and "error=0.333" in final
    assert "/5000" not in text and "<" not in final  # no total, no ETA


# ---------------------------------------------------------------------------
# run semantics: exit statuses, method switches
# ---------------------------------------------------------------------------

NOT_CONVERGED = '''
def run_problem(problem, out_dir, *, progress, animate):
    return {"converged": False, "stalled": False, "steps": problem.stop.max_steps, "formation_error": 2.5,
            "tol": problem.stop.tol, "collided": problem.seed == 7}
'''


@pytest.mark.parametrize("seed,status", [(0, 5), (7, 3)])
def test_a_run_that_does_not_converge_exits_5_in_one_line(tmp_path, monkeypatch, capsys, seed, status):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "not_converged_mod.py").write_text(NOT_CONVERGED)
    monkeypatch.syspath_prepend(str(mods))
    monkeypatch.setitem(registry.TABLES["driver"], "formation", "not_converged_mod")
    rc = cli.main(["run", str(CH2), "--out", str(tmp_path / "o"), "--quiet", "--set", f"problem.seed={seed}",
                   "--set", "stop.max_steps=77"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == status and len(err) == 1
    if status == 5:
        assert "ran to its limit (stop.max_steps = 77" in err[0] and "formation error 2.5 > tol 0.001" in err[0]
    else:
        assert "collision" in err[0]  # a collision is the more important news


def test_an_unfinished_thesis_special_formation_exits_with_its_overlap(tmp_path, capsys):
    # Theorem 4's loop capped at one iteration leaves Example 3's ellipses overlapping: not converged, and
    # the overlap (a collision of the answer) is the status it earns
    ch5 = ROOT / "problems" / "thesis" / "ch5-example3-F1.toml"
    rc = cli.main(["run", str(ch5), "--out", str(tmp_path / "o"), "--set", "method.max_iter=1", "--quiet"])
    io = capsys.readouterr()
    result = json.loads((tmp_path / "o" / "result.json").read_text())
    assert result["converged"] is False and result["collided"] is True and result["min_clearance"] <= 0
    assert rc == 3
    assert "OVERLAP" in io.err.splitlines()[0]  # said before the result was written


def test_method_switch_drops_the_keys_of_another_meaning_and_says_so(tmp_path, capsys):
    # issue 14: --method nlp on a Chapter 5 file kept max_iter = 1000 (the thesis's loop cap, passed to ipopt)
    # and mapping = ch5-random with kappa/eta
    out = tmp_path / "o"
    assert cli.main(["check", str(CH5), "--method", "nlp"]) == 0
    io = capsys.readouterr()
    import tomllib

    written = tomllib.loads(io.out)
    assert written["method"]["name"] == "nlp"
    assert not {"max_iter", "kappa", "eta", "mu", "epsilon"} & set(written["method"])
    assert written["mapping"] == {"name": "exact"}
    notes = [l for l in io.err.splitlines() if "note:" in l]
    assert len(notes) == 2
    assert all(k in notes[0] for k in ("method.max_iter = 1000", "method.kappa = 10", "method.eta = 5"))
    assert "[mapping] name = 'ch5-random'" in notes[1]
    # a switch within a family keeps the keys of the same meaning
    p3 = load_problem(CH2, method="thesis-ch3")
    assert (p3.method.R_sen, p3.method.R_avo, p3.method.d_stop, p3.method.dt) == (9.0, 5.0, 0.1, 0.1)
    # an explicit --set mapping.* keeps the user's mapping
    p = load_problem(CH5, method="nlp", overrides=['mapping.name="fixed"'])
    assert p.mapping.name == "fixed"


def test_carried_keys_follow_the_parameter_classes():
    import dataclasses

    from optformation import params as P

    for old, old_cls in P.METHODS.items():
        for new, new_cls in P.METHODS.items():
            keys = P.carried_keys(old, new)
            old_keys = set(P.file_keys(old_cls).values())
            new_keys = set(P.file_keys(new_cls).values())
            assert keys <= old_keys & new_keys
            if old == new:
                assert keys == new_keys
    assert "max_iter" not in P.carried_keys("thesis", "nlp")
    local = [f.name for f in dataclasses.fields(P.SpecialThesisParams) if f.metadata.get("local")]
    assert local == ["max_iter"]


# ---------------------------------------------------------------------------
# check, new, examples
# ---------------------------------------------------------------------------

def test_check_prints_the_file_with_every_default_filled_in(capsys):
    import dataclasses
    import tomllib

    from optformation import params as P

    assert cli.main(["check", str(CH2)]) == 0
    io = capsys.readouterr()
    assert "ok" in io.err and str(CH2) in io.err
    from optformation.problem import loads_problem

    assert loads_problem(io.out) == load_problem(CH2)
    table = tomllib.loads(io.out)
    fields = {f.metadata.get("file_key") or f.name for f in dataclasses.fields(P.Ch2Params)}
    assert fields <= set(table["method"])  # e.g. distance, which the file leaves to its default
    assert "distance" not in tomllib.loads(CH2.read_text())["method"]
    # every default that is set, except a qualifier of an unset key (stall_ratio without stall_window)
    d = P.StopParams()
    stop_fields = {f.name for f in dataclasses.fields(P.StopParams) if getattr(d, f.name) is not None
                   and not (f.metadata.get("only_with") and getattr(d, f.metadata["only_with"]) is None)}
    assert stop_fields <= set(table["stop"]) and "stall_ratio" not in table["stop"]


def test_check_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(CH2.read_text().replace("zeta = 0.3", "zeta = 3"))
    assert cli.main(["check", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[method.zeta]" in err[0] and str(bad) in err[0]


@pytest.mark.parametrize("kind,extra", [("formation", []), ("event-triggered", ["--n", "4"]),
                                        ("special_formation", ["--shape", "circle", "--seed", "3"])])
def test_new_writes_a_commented_file_equal_to_the_generator(kind, extra, capsys):
    from optformation.problem import generate_problem, loads_problem

    assert cli.main(["new", kind, *extra]) == 0
    text = capsys.readouterr().out
    n = int(extra[extra.index("--n") + 1]) if "--n" in extra else 8
    seed = int(extra[extra.index("--seed") + 1]) if "--seed" in extra else 0
    shape = extra[extra.index("--shape") + 1] if "--shape" in extra else "ellipse"
    assert loads_problem(text) == generate_problem(kind.replace("-", "_"), n, seed=seed, shape=shape)
    lines = text.splitlines()
    for header in ("[problem]", "[agents]", "[method]", "[mapping]"):
        k = lines.index(header)
        assert lines[k - 1].startswith("# ")  # a comment says what the table holds


def test_new_out_refuses_to_overwrite(tmp_path, capsys):
    f = tmp_path / "mine.toml"
    assert cli.main(["new", "formation", "--n", "3", "--out", str(f)]) == 0
    first = f.read_text()
    assert cli.main(["new", "formation", "--n", "4", "--out", str(f)]) == 2
    assert f.read_text() == first and "--force" in capsys.readouterr().err
    assert cli.main(["new", "formation", "--n", "4", "--out", str(f), "--force"]) == 0
    assert load_problem(f).n == 4


def test_examples_lists_and_copies_the_shipped_files(tmp_path, capsys):
    from optformation.problem import list_examples

    assert cli.main(["examples"]) == 0
    out = capsys.readouterr().out
    shipped = list_examples()
    assert len(shipped) >= 20
    for p in shipped:
        assert p.stem in out
    dest = tmp_path / "copy"
    assert cli.main(["examples", "--copy", str(dest)]) == 0
    for p in shipped:
        assert (dest / "problems" / p.parent.name / p.name).read_bytes() == p.read_bytes()
    assert cli.main(["examples", "--copy", str(dest)]) == 2  # no silent overwrite
    assert "--force" in capsys.readouterr().err


def test_run_finds_a_shipped_example_by_name(fake_runner, tmp_path):
    assert cli.main(["run", "ch2-example1", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    (call,) = fake_runner.CALLS
    assert call["problem"] == load_problem(CH2)
