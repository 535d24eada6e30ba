"""No traceback for any input: the command-line cases of issues 11 and 14, and a fuzz of mutated thesis files.

The invariant checked everywhere: the command ends with one of its
documented exit statuses, and a failure is one line on standard error that
names what is wrong -- never a traceback, never an "internal error" for bad
input.  A genuine bug is the one exception: one line, "please report", and a
traceback saved to a file (checked with a planted bug).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from optformation import __version__, cli, registry

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "problems" / "thesis"
CH2 = THESIS / "ch2-example1.toml"
CH3 = THESIS / "ch3-example.toml"
CH5 = THESIS / "ch5-example2-F1.toml"

EXIT_STATUSES = {0, 2, 3, 5, 74, 130}


def _cli(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli.main([str(a) for a in args])
    io = capsys.readouterr()
    assert "Traceback" not in io.err and "internal error" not in io.err, io.err
    assert rc in EXIT_STATUSES
    return rc, io.out, io.err


def _error_line(err: str) -> str:
    lines = [l for l in err.strip().splitlines() if "error:" in l]
    assert len(lines) == 1, err
    return lines[0]


# ---------------------------------------------------------------------------
# the reproducers of issue 11 item 5 and issue 14 item 7
# ---------------------------------------------------------------------------

BAD_VALUES = [
    # (problem, extra arguments, the key the one-line error must name)
    (CH2, ["--set", "method.dt=1e300"], "method.dt"),
    (CH3, ["--set", "method.dt=1e300"], "method.dt"),
    (CH5, ["--set", "method.eta=1e20"], "method.eta"),
    (CH5, ["--set", "method.kappa=100000000000000000000000"], "method.kappa"),
    (CH5, ["--set", "method.epsilon=1e300"], "method.epsilon"),
    (CH5, ["--method", "nlp", "--set", "method.ipopt_max_iter=1000000000000"], "method.ipopt_max_iter"),
    (CH2, ["--set", "stop.max_steps=1e300"], "stop.max_steps"),
    (CH2, ["--set", "problem.seed=1e30"], "problem.seed"),
    (CH2, ["--set", "agents.x=[3, 11, 2, -7, nan]"], "agents.x[4]"),
    (CH2, ["--set", "agents.a[0]=-inf"], "agents.a[0]"),
    (CH2, ["--set", "method.zeta=true"], "method.zeta"),
    (CH2, ["--set", "formation.points=[[1e308, 1e308]]"], "formation.points"),
]


@pytest.mark.parametrize("problem,extra,key", BAD_VALUES, ids=lambda v: v if isinstance(v, str) else None)
def test_overflowing_and_odd_values_are_one_line_naming_the_key(capsys, tmp_path, problem, extra, key):
    rc, _, err = _cli(capsys, "run", problem, "--out", tmp_path / "o", "--quiet", *extra)
    assert rc == 2
    assert f"[{key}]" in _error_line(err)
    assert not (tmp_path / "o").exists()  # refused before anything ran or was written


def test_a_coordinate_of_1e155_ends_in_a_documented_status(capsys, tmp_path):
    # was: the k-d tree's overflow as a traceback; the kernel and the audit now handle the scale
    rc, _, err = _cli(capsys, "run", CH2, "--out", tmp_path / "o", "--quiet",
                      "--set", "agents.x=[3, 11, 2, -7, 1e155]", "--set", "stop.max_steps=3",
                      "--set", 'method.distance="fast"')
    assert rc in (2, 5)
    if rc == 2:
        _error_line(err)


def test_deep_nesting_is_refused_without_recursion(capsys, tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 1000 + "]" * 1000 + "\n")  # 2 KB: RecursionError in the TOML parser
    rc, _, err = _cli(capsys, "run", deep, "--quiet")
    assert rc == 2 and "too deeply" in _error_line(err) and str(deep) in err
    inline = tmp_path / "inline.toml"
    inline.write_text("x = " + "{a = " * 40 + "1" + "}" * 40 + "\n")  # parses, but deeper than any problem file
    rc, _, err = _cli(capsys, "check", inline)
    assert rc == 2 and "too deeply" in _error_line(err)
    rc, _, err = _cli(capsys, "run", CH2, "--quiet", "--set", "method.zeta=" + "[" * 500 + "]" * 500)
    assert rc == 2 and "too deeply" in _error_line(err)


def test_problem_files_are_size_limited_without_reading_more(capsys, tmp_path):
    rc, _, err = _cli(capsys, "run", "/dev/zero", "--quiet")  # was: 10.7 GB resident, then MemoryError
    assert rc == 2 and "64 MB" in _error_line(err)
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:  # a sparse 65 MB file
        fh.truncate(65 * 1024 * 1024)
    rc, _, err = _cli(capsys, "check", big)
    assert rc == 2 and "64 MB" in _error_line(err) and str(big) in err


@pytest.mark.parametrize("out,what", [("/dev/null", "not a directory"), ("FILE", "is a file"),
                                      ("FILE/below", "is not a directory"), ("", "must name a directory")])
def test_bad_out_paths_are_one_line_before_anything_runs(capsys, tmp_path, out, what):
    (tmp_path / "FILE").write_text("x")
    out = out.replace("FILE", str(tmp_path / "FILE"))
    rc, _, err = _cli(capsys, "run", CH5, "--out", out, "--quiet")
    assert rc == 2
    line = _error_line(err)
    assert "--out" in line and what in line
    assert (tmp_path / "FILE").read_text() == "x"


def test_messages_say_the_path_once_and_no_none(capsys, tmp_path):
    missing = tmp_path / "nope.toml"
    _, _, err = _cli(capsys, "run", missing)
    line = _error_line(err)
    assert line.count(str(missing)) == 1 and "= None" not in line
    _, _, err = _cli(capsys, "run", CH2, "--quiet", "--set", "formaton.points=1")
    line = _error_line(err)
    assert "[formaton]:" in line and "= None" not in line and "did you mean 'formation'" in line


@pytest.mark.parametrize("args,suggestion", [
    (["--set", "method.R_se=9"], "R_sen"),
    (["--set", "method.r_sen=9"], "R_sen"),
    (["--method", "thesis-ch5"], "thesis-ch"),
    (["--method", "safety-fliter"], "safety-filter"),
    (["--set", 'mapping.name="exacts"'], "exact"),
    (["--set", 'problem.kind="formations"'], "formation"),
    (["--set", "stop.max_step=9"], "max_steps"),
])
def test_did_you_mean(capsys, tmp_path, args, suggestion):
    rc, _, err = _cli(capsys, "run", CH2, "--quiet", "--out", tmp_path / "o", *args)
    assert rc == 2 and f"did you mean '{suggestion}" in _error_line(err)


def test_did_you_mean_for_a_shipped_example_and_a_command(capsys):
    rc, _, err = _cli(capsys, "run", "ch2-exampel1", "--quiet")
    assert rc == 2 and "did you mean 'ch2-example1'" in _error_line(err)
    with pytest.raises(SystemExit) as exc:
        cli.main(["rn", "x"])
    assert exc.value.code == 2 and "did you mean 'run'" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"optformation {__version__}"


# ---------------------------------------------------------------------------
# the top-level handler
# ---------------------------------------------------------------------------

PLANTED = '''
def run_problem(problem, out_dir, *, progress, animate):
    raise {exc}

def solve(problem, *, progress=False):
    raise {exc}
'''


@pytest.fixture
def planted(tmp_path, monkeypatch):
    def plant(exc: str):
        mods = tmp_path / "mods"
        mods.mkdir(exist_ok=True)
        name = f"planted_{abs(hash(exc))}"
        (mods / f"{name}.py").write_text(PLANTED.format(exc=exc))
        monkeypatch.syspath_prepend(str(mods))
        monkeypatch.setitem(registry.TABLES["driver"], "special_formation", name)
    return plant


def test_a_bug_is_one_line_please_report_and_a_saved_traceback(planted, capsys, tmp_path):
    planted("ZeroDivisionError('float division by zero')")
    rc = cli.main(["run", str(CH5), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1
    assert "internal error: ZeroDivisionError: float division by zero" in err[0] and "please report" in err[0]
    saved = Path(re.search(r"the traceback is in (\S+?)\)?$", err[0]).group(1))
    text = saved.read_text()
    assert "Traceback (most recent call last)" in text and "ZeroDivisionError" in text and "planted_" in text
    saved.unlink()


def test_os_errors_are_one_line_naming_the_file(planted, capsys, tmp_path):
    planted("PermissionError(13, 'Permission denied', '/some/where/result.json')")
    rc = cli.main(["run", str(CH5), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 74 and len(err) == 1 and "/some/where/result.json: Permission denied" in err[0]


def test_ctrl_c_is_status_130(planted, capsys, tmp_path):
    planted("KeyboardInterrupt")
    assert cli.main(["run", str(CH5), "--out", str(tmp_path / "o"), "--quiet"]) == 130
    assert capsys.readouterr().err.strip() == "optformation run: interrupted"


def test_no_traceback_through_the_real_entry_point(tmp_path):
    # the console script's own process: status and standard error as a user sees them
    r = subprocess.run([sys.executable, "-m", "optformation", "run", "/dev/zero"], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


# ---------------------------------------------------------------------------
# fuzz: mutated thesis files through `optformation check` (validation only: fast)
# ---------------------------------------------------------------------------

ODD = ["1e300", "-1e300", "1e-300", "0", "-0.0", "-1", "9223372036854775807", "1e155", "nan", "inf", "-inf",
       "true", '"x"', "[]", "[[]]", "{}", "[1e308, 1e308]", "123456789012345678901234567890", '""', "0.5"]
FILES = sorted(THESIS.glob("*.toml"))
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.])")


@st.composite
def mutated_files(draw):
    path = draw(st.sampled_from(FILES))
    text = path.read_text()
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["value", "value", "value", "drop", "duplicate"]))
        k = draw(st.integers(0, len(lines) - 1))
        if how == "drop":
            del lines[k]
        elif how == "duplicate":
            lines.insert(k, lines[k])
        else:
            candidates = [(i, m) for i, l in enumerate(lines) for m in NUMBER.finditer(l)]
            if candidates:
                i, m = candidates[draw(st.integers(0, len(candidates) - 1))]
                lines[i] = lines[i][:m.start()] + draw(st.sampled_from(ODD)) + lines[i][m.end():]
        if not lines:
            lines = [""]
    return path.name, "\n".join(lines) + "\n"


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=mutated_files())
def test_fuzz_mutated_thesis_files_never_crash(case, tmp_path_factory, capsys):
    name, text = case
    path = tmp_path_factory.mktemp("fuzz") / name
    path.write_text(text)
    rc, out, err = _cli(capsys, "check", path)
    assert rc in (0, 2)
    if rc == 2:
        assert str(path) in _error_line(err)
    else:  # a valid mutation: the normalised printout is itself a valid file, equal to the input
        from optformation.problem import load_problem, loads_problem

        assert loads_problem(out) == load_problem(path)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["kappa", "eta", "mu", "epsilon", "max_iter", "d_safe", "objective"]),
       value=st.sampled_from(ODD))
def test_fuzz_overrides_of_a_chapter_5_run(key, value, tmp_path_factory, capsys):
    out = tmp_path_factory.mktemp("run")
    rc, _, err = _cli(capsys, "run", CH5, "--out", out / "o", "--quiet", "--set", f"method.{key}={value}")
    assert rc in (0, 2, 3, 5)
    if rc == 2:
        assert f"method.{key}" in _error_line(err)
