"""Outputs are never lost or mixed: atomic writes, the manifest outputs.json, --force, failed writes.

Each test sets up a directory (or a failing disk) whose right outcome is
known from the setup itself: which files an earlier run wrote, which file a
write fails on, whether the run collided.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from optformation import _io, cli, registry
from optformation._io import MANIFEST, TMP_PREFIX, OutputDir, atomic_path, write_json, write_text
from optformation.errors import ValidationError

ROOT = Path(__file__).resolve().parents[1]
CH5 = ROOT / "problems" / "thesis" / "ch5-example2-F1.toml"  # the thesis heuristic on circles: well under a second


def _tmp_files(d: Path) -> list[Path]:
    return [p for p in d.rglob("*") if p.name.startswith(TMP_PREFIX)]


def _manifest(d: Path) -> dict:
    return json.loads((d / MANIFEST).read_text())


# ---------------------------------------------------------------------------
# atomic writes
# ---------------------------------------------------------------------------

def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "result.json"
    write_text(target, "complete old result\n")
    with pytest.raises(RuntimeError):
        with _io.atomic_open(target, "w") as fh:
            fh.write("half of a new res")
            raise RuntimeError("the disk filled up")
    assert target.read_text() == "complete old result\n"
    assert _tmp_files(tmp_path) == []
    write_json(target, {"x": np.float64(1.5), "bad": float("nan"), "arr": np.arange(3)})
    assert json.loads(target.read_text()) == {"x": 1.5, "bad": None, "arr": [0, 1, 2]}


def test_atomic_path_keeps_the_suffix_for_writers_that_read_it(tmp_path):
    import matplotlib.pyplot as plt

    target = tmp_path / "figure.png"
    fig = plt.figure(figsize=(1, 1))
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp.name.startswith(TMP_PREFIX)
        fig.savefig(tmp)  # matplotlib takes the format from the suffix
    plt.close(fig)
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _tmp_files(tmp_path) == []


def test_temporary_files_get_the_mode_of_ordinary_files(tmp_path):
    # mkstemp would give 0o600; an output file is created like any other (0o666 less the umask)
    umask = os.umask(0o022)
    os.umask(umask)
    write_text(tmp_path / "a.txt", "x")
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~umask


def test_an_atomic_write_never_replaces_a_device_or_a_link(tmp_path):
    # a rename onto /dev/null would replace the device itself (a FIFO stands in for it here)
    import stat
    import threading

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()))
    reader.start()
    write_text(fifo, "through the pipe")
    reader.join(timeout=30)
    assert got == [b"through the pipe"] and stat.S_ISFIFO(os.lstat(fifo).st_mode)
    target = tmp_path / "real.toml"
    target.write_text("old")
    link = tmp_path / "link.toml"
    link.symlink_to(target.name)
    write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    with pytest.raises(IsADirectoryError):
        write_text(tmp_path, "x")
    assert _tmp_files(tmp_path) == []


def test_read_limited_never_reads_past_its_limit(tmp_path):
    assert _io.read_limited("/dev/zero", 1000) is None  # an endless device: refused after 1001 bytes
    f = tmp_path / "f"
    f.write_bytes(b"a" * 1000)
    assert _io.read_limited(f, 1000) == b"a" * 1000
    assert _io.read_limited(f, 999) is None


# ---------------------------------------------------------------------------
# OutputDir
# ---------------------------------------------------------------------------

def _earlier_run(d: Path, names=("result.json", "trajectory.npz", "trajectories.png", "sub/animation.gif")) -> None:
    od = OutputDir(d, command="run", problem="earlier", argv=["run"]).prepare()
    with od:
        for n in names:
            (d / n).parent.mkdir(parents=True, exist_ok=True)
            write_text(d / n, n)


def test_outputdir_refuses_an_earlier_run_and_force_removes_exactly_its_files(tmp_path):
    d = tmp_path / "out"
    _earlier_run(d)
    (d / "notes.txt").write_text("the user's own file")
    with pytest.raises(ValidationError) as info:
        OutputDir(d, command="run").prepare()
    assert info.value.field == "--out" and "--force" in str(info.value) and "4 files" in str(info.value)
    od = OutputDir(d, command="run").prepare(force=True)
    assert sorted(p.relative_to(d).as_posix() for p in od.removed) == sorted(
        ["result.json", "trajectory.npz", "trajectories.png", "sub/animation.gif"])
    left = sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))
    assert left == sorted([MANIFEST, "notes.txt"])  # the emptied sub-directory went too; the user's file stayed


def test_force_never_follows_a_manifest_entry_out_of_the_directory(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    outside = tmp_path / "precious.txt"
    outside.write_text("keep me")
    inside = d / "result.json"
    inside.write_text("{}")
    (d / MANIFEST).write_text(json.dumps({"command": "run", "files": [
        "../precious.txt", str(outside), "result.json", "sub/../../precious.txt", "", 7]}))
    OutputDir(d, command="run").prepare(force=True)
    assert outside.read_text() == "keep me"
    assert not inside.exists()


def test_a_directory_not_written_by_optformation(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("x")
    with pytest.raises(ValidationError) as info:
        OutputDir(d, command="run").prepare()
    assert "no outputs.json" in str(info.value)
    od = OutputDir(d, command="run").prepare(force=True)
    assert od.kept_foreign == 1 and (d / "thesis.tex").read_text() == "x"
    with od:
        write_text(d / "result.json", "{}")
    assert [p.name for p in od.files] == ["result.json"]  # the user's file is not "ours"


def test_an_unreadable_manifest_is_never_a_licence_to_delete(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    (d / "result.json").write_text("{}")
    (d / MANIFEST).write_text("{ not json")
    with pytest.raises(ValidationError) as info:
        OutputDir(d, command="run").prepare(force=True)
    assert "unreadable" in str(info.value)
    assert (d / "result.json").exists()


@pytest.mark.parametrize("bad,what", [("/dev/null", "not a directory"), ("FILE", "is a file"),
                                      ("FILE/sub", "is not a directory"), ("", "must name a directory")])
def test_bad_output_paths_are_validation_errors(tmp_path, bad, what):
    (tmp_path / "FILE").write_text("x")
    path = bad.replace("FILE", str(tmp_path / "FILE")) if bad else bad
    with pytest.raises(ValidationError) as info:
        OutputDir(path, command="run").prepare()
    assert info.value.field == "--out" and what in str(info.value)


def test_the_manifest_records_writes_as_they_happen(tmp_path):
    d = tmp_path / "out"
    od = OutputDir(d, command="run", problem="p", problem_sha256="abc", argv=["run", "p"]).prepare()
    with od:
        write_text(d / "problem.toml", "x")
        m = _manifest(d)  # already on disk while the run goes on
        assert m["files"] == ["problem.toml"] and m["complete"] is False and m["finished"] is None
        (d / "figure.png").write_bytes(b"written by another library")  # not through _io: found at the end
    m = _manifest(d)
    assert m["files"] == ["problem.toml", "figure.png"] and m["complete"] is True
    assert m["problem"] == "p" and m["problem_sha256"] == "abc" and m["argv"] == ["run", "p"]
    from optformation import __version__

    assert m["version"] == __version__


# ---------------------------------------------------------------------------
# optformation run: never mixed
# ---------------------------------------------------------------------------

def test_run_twice_refuses_then_force_replaces_without_mixing(tmp_path, capsys):
    d = tmp_path / "out"
    assert cli.main(["run", str(CH5), "--out", str(d), "--quiet"]) == 0
    first = set(_manifest(d)["files"])
    assert first == {"problem.toml", "result.json", "special_formation.png"}
    stale = d / "trajectory.npz"  # as if an earlier simulation had left it (listed in its manifest)
    stale.write_bytes(b"old")
    m = _manifest(d)
    m["files"].append("trajectory.npz")
    (d / MANIFEST).write_text(json.dumps(m))
    capsys.readouterr()
    assert cli.main(["run", str(CH5), "--out", str(d), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0] and "earlier run" in err[0]
    assert stale.exists()
    assert cli.main(["run", str(CH5), "--out", str(d), "--force", "--method", "nlp"]) == 0
    out = capsys.readouterr().out
    listed = out.split("outputs:")[1].split()
    assert sorted(Path(p).name for p in listed) == sorted(first)
    assert not stale.exists()
    m = _manifest(d)
    assert set(m["files"]) == first and m["complete"] is True
    assert m["problem_sha256"] == hashlib.sha256((d / "problem.toml").read_bytes()).hexdigest()
    assert "nlp" in (d / "problem.toml").read_text() and json.loads((d / "result.json").read_text())["method"] == "nlp"


INTERRUPTED = '''
import json

def run_problem(problem, out_dir, *, progress, animate):
    from optformation._io import write_json
    write_json(out_dir / "result.json", {"steps": 1})
    raise KeyboardInterrupt
'''


def test_an_interrupted_run_leaves_a_manifest_that_force_can_clean(tmp_path, monkeypatch, capsys):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "interrupted_mod.py").write_text(INTERRUPTED)
    monkeypatch.syspath_prepend(str(mods))
    monkeypatch.setitem(registry.TABLES["driver"], "special_formation", "interrupted_mod")
    d = tmp_path / "out"
    assert cli.main(["run", str(CH5), "--out", str(d), "--quiet"]) == 130
    assert "interrupted" in capsys.readouterr().err
    m = _manifest(d)
    assert m["complete"] is False and m["files"] == ["problem.toml", "result.json"]
    monkeypatch.setitem(registry.TABLES["driver"], "special_formation", "optformation.runs.special_formation")
    assert cli.main(["run", str(CH5), "--out", str(d), "--quiet", "--force"]) == 0
    assert json.loads((d / "result.json").read_text())["method"] == "thesis"


# ---------------------------------------------------------------------------
# failed writes: results before figures, the outcome before any write
# ---------------------------------------------------------------------------

def _no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "special_formation.png")


def test_a_failed_figure_is_a_warning_and_the_result_is_kept(tmp_path, monkeypatch, capsys):
    import optformation.plotting as plotting

    monkeypatch.setattr(plotting, "save", _no_space)
    d = tmp_path / "out"
    assert cli.main(["run", str(CH5), "--out", str(d)]) == 0
    io = capsys.readouterr()
    assert "warning" in io.err and os.strerror(errno.ENOSPC) in io.err
    result = json.loads((d / "result.json").read_text())
    assert result["converged"] is True and result["figures"] == []
    assert set(_manifest(d)["files"]) == {"problem.toml", "result.json"}


def _colliding_result():
    """Two ellipses driven through each other by the proportional controller, no avoidance: a real collision."""
    from optformation.geometry import EllipseArray
    from optformation.params import ProportionalParams
    from optformation.simulation import Simulation

    ctrl = registry.get("controller", "proportional")(ProportionalParams())
    E = EllipseArray(np.array([[-3.0, 0.0], [3.0, 0.0]]), np.array([1.0, 1.0]), np.array([0.5, 0.5]), np.zeros(2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Simulation(E, np.array([[3.0, 0.0], [-3.0, 0.0]]), controller=ctrl, dt=0.2, max_steps=40, tol=1e-3).run()


@pytest.mark.parametrize("collides", [False, True])
def test_a_failed_result_write_is_one_line_with_the_exit_status_the_run_earned(tmp_path, monkeypatch, capsys, collides):
    import optformation.runs.formation as formation

    result = _colliding_result()
    assert result.collided  # the setup: a proven contact
    if not collides:
        result.collisions.clear()
        result.converged = True
    monkeypatch.setattr(formation, "simulate_problem", lambda problem, progress=False: result)

    def disk_full(path, **arrays):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(_io, "savez", disk_full)
    d = tmp_path / "out"
    rc = cli.main(["run", str(ROOT / "problems" / "thesis" / "ch2-example1.toml"), "--out", str(d), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == (3 if collides else 74)
    failure = [l for l in err if "cannot write" in l]
    assert len(failure) == 1 and "trajectory.npz" in failure[0] and os.strerror(errno.ENOSPC) in failure[0]
    assert "Traceback" not in "\n".join(err)
    if collides:
        warning = next(k for k, l in enumerate(err) if "COLLISION" in l)
        assert warning < err.index(failure[0])  # the collision is said before the write that failed
    # result.json went first and is whole
    assert json.loads((d / "result.json").read_text())["collided"] is collides
    assert not (d / "trajectory.npz").exists() and _tmp_files(d) == []


def test_a_file_size_limit_costs_the_figure_not_the_result(tmp_path):
    # ulimit -f: a real failing disk for the subprocess (SIGXFSZ ignored, so the write fails with EFBIG)
    limit = 16 * 1024  # problem.toml and result.json are ~2 KB, special_formation.png ~60 KB

    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    d = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "optformation", "run", str(CH5), "--out", str(d), "--quiet"],
                       capture_output=True, text=True, timeout=120, preexec_fn=preexec, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "warning" in r.stderr and os.strerror(errno.EFBIG) in r.stderr
    assert json.loads((d / "result.json").read_text())["converged"] is True
    assert not (d / "special_formation.png").exists() and _tmp_files(d) == []
