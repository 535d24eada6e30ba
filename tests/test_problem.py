"""Problem files: validation, the thesis transcriptions, round trips, generated families."""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from _sampled import sampled_pair_distances

from optformation.errors import ProblemFileError, ValidationError
from optformation.geometry import EllipseArray
from optformation.params import Ch2Params, Ch4Params, MappingParams, SpecialThesisParams
from optformation.problem import (
    CONTACT_TOL,
    Agents,
    apply_overrides,
    check_initial_separation,
    dump_problem,
    dumps_problem,
    generate_problem,
    load_problem,
    loads_problem,
    problem_from_dict,
    problem_to_dict,
)

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
THESIS_DIR = PROBLEMS / "thesis"
# the problem files (problems/sweeps/ holds sweep files, another format: tests/test_sweep_spec.py)
ALL_FILES = sorted(p for group in ("thesis", "generated") for p in (PROBLEMS / group).glob("*.toml"))
THESIS_TEXT = Path(os.environ.get("OPTFORMATION_THESIS", "/work/shared/seed/000_8dbaa42999852e9d.txt"))


def thesis(name: str):
    return load_problem(THESIS_DIR / f"{name}.toml")


# ---------------------------------------------------------------------------
# an independent TOML writer for mutated documents (not the one under test)
# ---------------------------------------------------------------------------

def _val(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(doc: dict) -> str:
    out = []

    def table(header, t, array=False):
        out.append(f"[[{header}]]" if array else f"[{header}]")
        for k, v in t.items():
            if not isinstance(v, dict):
                out.append(f"{k} = {_val(v)}")
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{header}.{k}", v)

    for k, v in doc.items():
        if isinstance(v, dict):
            table(k, v)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                table(k, x, array=True)
        else:
            out.insert(0, f"{k} = {_val(v)}")
    return "\n".join(out) + "\n"


DELETE = object()


def mutate(doc: dict, key: str, value) -> dict:
    """Set (or delete) a dotted key such as ``agents.a[2]`` or ``formations[1].probability``."""
    doc = copy.deepcopy(doc)
    parts = key.split(".")
    node = doc
    for depth, part in enumerate(parts):
        m = re.fullmatch(r"([A-Za-z_][\w-]*)((?:\[\d+\])*)", part)
        name, idx = m.group(1), [int(i) for i in re.findall(r"\d+", m.group(2))]
        last = depth == len(parts) - 1
        if last and not idx:
            if value is DELETE:
                del node[name]
            else:
                node[name] = value
            return doc
        node = node.setdefault(name, {})
        for j, i in enumerate(idx):
            if last and j == len(idx) - 1:
                if value is DELETE:
                    del node[i]
                else:
                    node[i] = value
                return doc
            node = node[i]
    return doc


def base_doc(name: str) -> dict:
    import tomllib

    return tomllib.loads((THESIS_DIR / f"{name}.toml").read_text())


# ---------------------------------------------------------------------------
# every committed file loads
# ---------------------------------------------------------------------------

def test_problem_files_exist():
    names = {p.stem for p in THESIS_DIR.glob("*.toml")}
    expected = {"ch2-example1", "ch2-example2", "ch2-example3", "ch3-example", "ch4-example1", "ch4-example2"}
    expected |= {f"ch5-example{e}-F{k}" for e in (1, 2, 3) for k in (1, 2, 3, 4)}
    assert expected <= names
    assert len(list((PROBLEMS / "generated").glob("*.toml"))) >= 6


@pytest.mark.parametrize("path", ALL_FILES, ids=lambda p: str(p.relative_to(PROBLEMS)))
def test_every_committed_file_loads(path):
    p = load_problem(path)
    assert p.name == path.stem
    assert p.path == str(path)
    assert p.n == p.agents.positions.shape[0] >= 1
    if p.kind == "special_formation":
        assert p.formation is None and len(p.formations) == len(p.probabilities) >= 1
        assert math.isclose(math.fsum(p.probabilities), 1.0, abs_tol=1e-9)
        assert all(f.shape == (p.n, 2) for f in p.formations)
    else:
        assert p.formations is None and p.formation.shape == (p.n, 2)


def test_problem_names_unique():
    names = [load_problem(p).name for p in ALL_FILES]
    assert len(names) == len(set(names))


# ---------------------------------------------------------------------------
# the thesis data, checked against the thesis text
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def text():
    if not THESIS_TEXT.exists():
        pytest.skip("thesis text not available (set OPTFORMATION_THESIS)")
    return THESIS_TEXT.read_text()


def _section(text, start, end):
    i = text.index(start)
    return text[i:text.index(end, i)]


_STATE_2 = r"x_\{(\d+)0\} \\\\ y_\{\d+0\} \\\\ \\phi_\{?\d+\}? \\end\{bmatrix\} = \\begin\{bmatrix\} (-?\d+) \\\\ (-?\d+) \\\\ (-?\d+)\^\\circ"
_SHAPE_2 = r"a_\{?(\d+)\}? \\\\ b_\{?\d+\}? \\end\{bmatrix\} = \\begin\{bmatrix\} (\d+) \\\\ (\d+)"
_F_2 = r"f_\{?(\d+)\}? = \\begin\{bmatrix\} (-?\d+) \\\\ (-?\d+)"


def _check_agents(p, states, shapes):
    assert p.n == len(states) == len(shapes)
    np.testing.assert_array_equal(p.agents.positions, [[float(s[1]), float(s[2])] for s in states])
    np.testing.assert_allclose(np.degrees(p.agents.headings), [float(s[3]) for s in states], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(p.agents.a, [float(s[1]) for s in shapes])
    np.testing.assert_array_equal(p.agents.b, [float(s[2]) for s in shapes])


def test_chapter2_matches_thesis_text(text):
    s = _section(text, "## 2.4 Simulation examples", "## 2.5 Conclusion")
    states, shapes, points = re.findall(_STATE_2, s), re.findall(_SHAPE_2, s), re.findall(_F_2, s)
    assert len(states) == 15 and len(shapes) == 15 and len(points) == 15
    maps = [[int(v) for v in re.findall(r"\d+", m)] for m in re.findall(r"F_\{opt\} = \\\{([\d \\]+)\\\}", s)]
    for name in ("ch2-example1", "ch2-example2"):
        p = thesis(name)
        _check_agents(p, states[:5], shapes[:5])
        np.testing.assert_array_equal(p.formation, [[float(x), float(y)] for _, x, y in points[:5]])
    p3 = thesis("ch2-example3")
    _check_agents(p3, states[5:], shapes[5:])
    np.testing.assert_array_equal(p3.formation, [[float(x), float(y)] for _, x, y in points[5:]])
    # mappings: 1-based in the thesis, 0-based inside
    assert thesis("ch2-example1").mapping.initial == tuple(v - 1 for v in maps[0])
    assert thesis("ch2-example2").mapping.initial == tuple(v - 1 for v in maps[1])
    assert p3.mapping.initial == tuple(v - 1 for v in maps[2])
    # parameters of Section 2.4
    for key, field in (("R_{sen}", "R_sen"), ("R_{avo}", "R_avo"), ("\\zeta", "zeta"), ("d_{stop}", "d_stop")):
        value = float(re.search(re.escape(key) + r" = ([\d.]+)", s).group(1))
        for name in ("ch2-example1", "ch2-example2", "ch2-example3"):
            assert getattr(thesis(name).method, field) == value
    delta = float(re.search(r"tangents searching algorithm is given as (\d+(?:\.\d+)?)", s).group(1))
    assert thesis("ch2-example1").method.delta == delta
    eta_3 = int(re.search(r"(\d+) mappings are randomly generated", s).group(1))
    assert p3.mapping.eta == eta_3
    eta_2 = int(re.search(r"It is assumed that (\d+) mapping decisions are generated", s).group(1))
    assert thesis("ch2-example2").mapping.eta == eta_2


def test_chapter2_spot_values():
    """A few values re-read from the thesis by hand (independent of the text parser)."""
    p = thesis("ch2-example1")
    assert p.agents.positions[1].tolist() == [11.0, 10.0]
    assert math.isclose(p.agents.headings[2], math.radians(111))
    assert (p.agents.a[4], p.agents.b[4]) == (7.0, 4.0)
    assert p.mapping.name == "fixed"
    assert p.mapping.initial == (2, 0, 1, 4, 3)
    assert isinstance(p.method, Ch2Params) and math.isclose(p.method.gamma, math.pi / 180)
    p3 = thesis("ch2-example3")
    assert p3.agents.positions[2].tolist() == [2.0, 15.0]  # Example 3 moves agent 3 to y = 15
    assert p3.formation[3].tolist() == [-6.0, -6.0]
    assert p3.mapping.initial == (2, 0, 1, 4, 3, 6, 5, 7, 8, 9)


def test_chapter3_matches_thesis_text(text):
    s = _section(text, "### 3.5 Simulation results", "### 3.6 Conclusion")
    p = thesis("ch3-example")
    _check_agents(p, re.findall(_STATE_2, s), re.findall(_SHAPE_2, s))
    F = re.search(r"F = \\\{(.*?)\\\}", s).group(1)
    np.testing.assert_array_equal(p.formation, [[float(x), float(y)] for x, y in re.findall(r"\[(-?\d+), (-?\d+)\]", F)])
    m = p.method
    assert m.R_sen == float(re.search(r"R_\{sen\} = ([\d.]+)", s).group(1))
    assert m.R_avo == float(re.search(r"R_\{avo\} = ([\d.]+)", s).group(1))
    assert m.sigma == float(re.search(r"\\sigma = ([\d.]+)", s).group(1))
    assert m.epsilon == float(re.search(r"\\varepsilon = ([\d.]+)", s).group(1))
    assert m.lam == float(re.search(r"\\lambda = ([\d.]+)", s).group(1))
    assert p.mapping.name == "adaptive"
    assert p.mapping.kappa == int(re.search(r"\\kappa = (\d+)", s).group(1))
    assert "eta" in p.description and "Thesis note" in p.description


def test_chapter4_matches_thesis_text(text):
    s = _section(text, "## 4.4 Simulation examples", "## 4.5 Conclusion")
    states = re.findall(r"\[v_\{\d+\}, w_\{\d+\}, \\phi_\{?\d+\}?\]\^T &= \[(-?\d+), (-?\d+), (\d+)\^\\circ\]", s)
    shapes = re.findall(r"\[a_\{?(\d+)\}?, b_\{?\d+\}?\] &?= \[(\d+), (\d+)\]", s)
    points = re.findall(r"f_\{?(\d+)\}? &= \[(-?\d+), (-?\d+)\]", s)
    tref = re.findall(r"T_(\d)\^\{ref\} = \[([\d. \\]+?)\]", s)
    assert len(states) == len(shapes) == len(points) == 10 and len(tref) == 2
    t_ref = [float(v) for _, body in tref for v in re.findall(r"[\d.]+", body)]
    scal = {k: float(v) for k, v in re.findall(r"\\(alpha|beta|gamma) = ([\d.]+)", s)}
    for name in ("ch4-example1", "ch4-example2"):
        p = thesis(name)
        _check_agents(p, [("",) + st for st in states], shapes)
        np.testing.assert_array_equal(p.formation, [[float(x), float(y)] for _, x, y in points])
        assert isinstance(p.method, Ch4Params)
        assert p.method.T_ref == tuple(t_ref)
        assert (p.method.alpha, p.method.beta, p.method.gamma) == (scal["alpha"], scal["beta"], scal["gamma"])
    e1, e2 = thesis("ch4-example1"), thesis("ch4-example2")
    assert e1.mapping.name == "fixed" and e1.mapping.initial == tuple(range(10)) and not e1.method.rotation
    assert e2.mapping.name == "nearest" and e2.method.rotation


def test_chapter4_initial_distance_is_about_110():
    """Figure 4.3: the initial sum of distances to F (identity mapping) is 'about 110'."""
    p = thesis("ch4-example1")
    total = float(np.linalg.norm(p.agents.positions - p.formation, axis=1).sum())
    assert abs(total - p.reference.distance) < 0.05 * p.reference.distance
    assert p.reference.distance == 110


def test_chapter5_matches_thesis_text(text):
    s = text[text.index("## 5.5 Simulation results"):text.index("## 5.6 Conclusion")]
    e1 = s[: s.index("**Example 2**")]
    e2 = s[s.index("**Example 2**"): s.index("**Example 3**")]
    e3 = s[s.index("**Example 3**"):]

    def forms(seg):
        out = {}
        for k, body in re.findall(r"F\^(\d) &= \\\{(.*?)\\\}", seg, flags=re.S):
            out[int(k)] = [[float(x), float(y)] for x, y in re.findall(r"\((-?\d+)\s*\\?\s*(-?\d+)\)", body)]
        return out

    def positions(seg, lab):
        out = {}
        for k, body in re.findall(r"P_(\d)\(" + lab + r"\) &?= \\\{(.*?)\\\}", seg, flags=re.S):
            out[int(k)] = [[float(x), float(y.replace(" ", ""))]
                           for x, y in re.findall(r"\((-?[\d.]+)\s*(?:\\quad|\\)?\s*(-?\s*[\d.]+)\)", body)]
        return out

    F1, F2 = forms(e1), forms(e2)
    q = [float(v) for _, v in re.findall(r"q\^(\d) = ([\d.]+)", e1)][:4]
    mop = {}
    for k, body in re.findall(r"m_\{op\}\(F\^(\d)\) &= \\left\\\{ \\begin\{array\}\{ccccc\}(.*?)\\end\{array\}", e1, flags=re.S):
        mop[int(k)] = [[int(v) for v in re.findall(r"\d", row)] for row in body.split("\\\\")]
    radii = [float(v) for v in re.findall(r"\d", re.search(r"r = \\\{([\d \\]+)\\\}", e2).group(1))]
    ell = re.findall(r"\[a_(\d), b_\d, \\theta_\d\] &= \[(\d+), (\d+), (\d+)\^\\circ\]", e3)
    Pc, Pe = positions(e2, "c"), positions(e3, "e")
    assert len(F1) == len(F2) == len(mop) == len(Pc) == len(Pe) == 4 and len(ell) == 5
    for ex, F in ((1, F1), (2, F2), (3, F2)):
        for k in (1, 2, 3, 4):
            p = thesis(f"ch5-example{ex}-F{k}")
            assert p.kind == "special_formation" and p.n == 5
            for s_ in range(4):
                np.testing.assert_array_equal(p.formations[s_], F[s_ + 1])
            np.testing.assert_array_equal(p.probabilities, q)
            # agent j starts at point j of F^k
            np.testing.assert_array_equal(p.agents.positions, F[k])
            assert isinstance(p.method, SpecialThesisParams)
            assert (p.method.kappa, p.method.eta) == (10, 5)
            if ex == 1:
                assert p.agents.shape == "point"
                expected = [np.array(mop[s_][k - 1]) - 1 for s_ in (1, 2, 3, 4)]
                assert [m.tolist() for m in p.reference.mappings] == [m.tolist() for m in expected]
            elif ex == 2:
                assert p.agents.shape == "circle"
                np.testing.assert_array_equal(p.agents.r, radii)
                np.testing.assert_array_equal(p.reference.positions, Pc[k])
                assert (p.method.mu, p.method.epsilon) == (0.3, 0.2)
            else:
                assert p.agents.shape == "ellipse"
                np.testing.assert_array_equal(p.agents.a, [float(e[1]) for e in ell])
                np.testing.assert_array_equal(p.agents.b, [float(e[2]) for e in ell])
                np.testing.assert_allclose(np.degrees(p.agents.headings), [float(e[3]) for e in ell], atol=1e-12)
                np.testing.assert_array_equal(p.reference.positions, Pe[k])
            if ex in (2, 3):
                assert "Example 1's" in p.description


def test_chapter5_reference_mappings_are_consistent():
    """Agents located in F^k map to F^k by the identity (row k of m_op(F^k))."""
    for k in (1, 2, 3, 4):
        p = thesis(f"ch5-example1-F{k}")
        assert p.reference.mappings[k - 1].tolist() == list(range(5))
        for m in p.reference.mappings:
            assert sorted(m.tolist()) == list(range(5))


def _sampled_overlap(centres, a, b, headings, samples=2000):
    """Independent overlap test: dense boundary sampling plus containment of sampled points.

    Returns ``(overlap, smallest sampled gap)``; pairs whose bounding discs are
    disjoint cannot overlap and are skipped.
    """
    from scipy.spatial import cKDTree

    E = EllipseArray(centres, a, b, headings)
    th = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    pts = [E[i].boundary_points(th) for i in range(len(E))]
    R = np.maximum(E.a, E.b)
    gaps = [np.inf]
    for i in range(len(E)):
        for j in range(i + 1, len(E)):
            cd = float(np.linalg.norm(E.centers[i] - E.centers[j]))
            if cd > R[i] + R[j]:
                gaps.append(cd - R[i] - R[j])
                continue
            if E[j].contains(pts[i]).any() or E[i].contains(pts[j]).any():
                return True, 0.0
            gaps.append(cKDTree(pts[j]).query(pts[i])[0].min())
    return False, min(gaps)


@pytest.mark.parametrize("ex,lab", [(2, "c"), (3, "e")])
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_chapter5_printed_special_formations_do_not_overlap(ex, lab, k):
    """The thesis claims its P_k(c), P_k(e) are overlap-free: a check of the transcription."""
    p = thesis(f"ch5-example{ex}-F{k}")
    a, b = p.agents.semi_axes
    overlap, gap = _sampled_overlap(p.reference.positions, a, b, p.agents.headings)
    assert not overlap and gap > 0


@pytest.mark.parametrize("path", sorted(THESIS_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_thesis_initial_states_are_separated(path):
    """Assumption 3 holds for every thesis example (independent sampled check)."""
    p = load_problem(path)
    if p.agents.shape == "point":
        d = np.linalg.norm(p.agents.positions[:, None] - p.agents.positions[None], axis=-1)
        assert np.all(d[np.triu_indices(p.n, 1)] > 0)
        return
    a, b = p.agents.semi_axes
    overlap, gap = _sampled_overlap(p.agents.positions, a, b, p.agents.headings, samples=1000)
    assert not overlap and gap > 0


# ---------------------------------------------------------------------------
# validation: every path gives a ProblemFileError naming the file and the key
# ---------------------------------------------------------------------------

CH2_BAD = [
    ("problem.name", DELETE, "problem.name"),
    ("problem.name", "bad name!", "problem.name"),
    ("problem.name", 3, "problem.name"),
    ("problem.kind", "swarm", "problem.kind"),
    ("problem.kind", DELETE, "problem.kind"),
    ("problem.seed", -1, "problem.seed"),
    ("problem.seed", 1.5, "problem.seed"),
    ("problem.seed", "0", "problem.seed"),
    ("problem.title", 5, "problem.title"),
    ("problem.author", "x", "problem.author"),
    ("extras", {"a": 1}, "extras"),
    ("formations", [{"points": [[0, 0]], "probability": 1.0}], "formations"),
    ("problem", DELETE, "problem"),
    ("agents", DELETE, "agents"),
    ("agents.x", DELETE, "agents.x"),
    ("agents.x", 3, "agents.x"),
    ("agents.x", [], "agents.x"),
    ("agents.y", [1, 2, 3], "agents.y"),
    ("agents.x[0]", float("nan"), "agents.x[0]"),
    ("agents.y[3]", float("inf"), "agents.y[3]"),
    ("agents.x[1]", True, "agents.x[1]"),
    ("agents.x[2]", "2", "agents.x[2]"),
    ("agents.a[2]", -1, "agents.a[2]"),
    ("agents.a[2]", 0, "agents.a[2]"),
    ("agents.b[4]", float("nan"), "agents.b[4]"),
    ("agents.a", "big", "agents.a"),
    ("agents.a", [5, 6, 4], "agents.a"),
    ("agents.b", DELETE, "agents.b"),
    ("agents.r", [1, 1, 1, 1, 1], "agents.r"),
    ("agents.heading_deg[1]", "north", "agents.heading_deg[1]"),
    ("agents.heading_deg", [0, 1, 2, 3], "agents.heading_deg"),
    ("agents.colour", "red", "agents.colour"),
    ("agents.x[1]", 3, "agents"),  # agent 2 moved onto agent 1: overlap
    ("formation", DELETE, "formation"),
    ("formation", 5, "formation"),
    ("formation.points", DELETE, "formation.points"),
    ("formation.points", [[0, 0], [1, 1]], "formation.points"),
    ("formation.points[1]", [1, 2, 3], "formation.points[1]"),
    ("formation.points[1]", 7, "formation.points[1]"),
    ("formation.points[1][0]", "a", "formation.points[1][0]"),
    ("formation.points[2]", [-10, 8], "formation.points[2]"),  # duplicates point 0
    ("formation.scale", 2, "formation.scale"),
    ("method", DELETE, "method"),
    ("method.name", DELETE, "method.name"),
    ("method.name", "nlp", "method.name"),
    ("method.name", "thesis-ch9", "method.name"),
    ("method.R_sen", -1, "method.R_sen"),
    ("method.R_sen", "9", "method.R_sen"),
    ("method.R_avo", 10, "method.R_avo"),
    ("method.zeta", 1.5, "method.zeta"),
    ("method.zeta", 0, "method.zeta"),
    ("method.d_stop", 0, "method.d_stop"),
    ("method.delta", 4, "method.delta"),
    ("method.gamma_deg", 0, "method.gamma_deg"),
    ("method.gamma_deg", 180, "method.gamma_deg"),
    ("method.gamma", 0.01, "method.gamma"),
    ("method.rotation", 1, "method.rotation"),
    ("method.distance", "exactly", "method.distance"),
    ("method.dt", -0.1, "method.dt"),
    ("method.sigma", 0.1, "method.sigma"),
    ("mapping.name", "ch5-random", "mapping.name"),
    ("mapping.name", "magic", "mapping.name"),
    ("mapping.initial", [1, 2, 3, 4], "mapping.initial"),
    ("mapping.initial", [1, 2, 3, 4, 6], "mapping.initial"),
    ("mapping.initial", [0, 1, 2, 3, 4], "mapping.initial"),
    ("mapping.initial", [1, 1, 2, 3, 4], "mapping.initial"),
    ("mapping.initial", [1.0, 2.0, 3.0, 4.0, 5.0], "mapping.initial"),
    ("mapping.initial", "3 1 2 5 4", "mapping.initial"),
    ("mapping.eta", 5, "mapping.eta"),  # not used by "fixed"
    ("mapping.order", 1, "mapping.order"),
    ("stop.max_steps", 0, "stop.max_steps"),
    ("stop.max_steps", 10.5, "stop.max_steps"),
    ("stop.tol", -1e-3, "stop.tol"),
    ("stop.max_time", 0, "stop.max_time"),
    ("stop.stall_window", 0, "stop.stall_window"),
    ("stop.stall_window", "long", "stop.stall_window"),
    ("stop.stall_ratio", 1.5, "stop.stall_ratio"),
    ("stop.stall_ratio", 0, "stop.stall_ratio"),
    ("stop.patience", 3, "stop.patience"),
    ("stop", 3, "stop"),
    ("reference.rounds", -1, "reference.rounds"),
    ("reference.positions", [[0, 0]], "reference.positions"),
    ("reference.distance", "far", "reference.distance"),
    ("reference.mappings", [[1, 2, 2, 4, 5]], "reference.mappings[0]"),
    ("reference.figure", 2, "reference.figure"),
]

CH2_RANDOM_BAD = [
    ("mapping.eta", 0, "mapping.eta"),
    ("mapping.eta", 2.5, "mapping.eta"),
    ("mapping.kappa", 6, "mapping.kappa"),  # not used by "random"
]

CH4_BAD = [
    ("method.alpha", 0.5, "method.alpha"),
    ("method.alpha", 1.0, "method.alpha"),
    ("method.beta", 1.0, "method.beta"),
    ("method.beta", 0, "method.beta"),
    ("method.gamma", 0, "method.gamma"),
    ("method.T_ref", [0.5, 0.5], "method.T_ref"),
    ("method.T_ref[3]", 0, "method.T_ref[3]"),
    ("method.T_ref[3]", "a", "method.T_ref[3]"),
    ("method.T_ref", 0.5, "method.T_ref"),
    ("method.rho_deg", [], "method.rho_deg"),
    ("method.rho_deg[1]", 200, "method.rho_deg[1]"),
    ("method.theta_max_deg", 100, "method.theta_max_deg"),
    ("method.collision_time", "never", "method.collision_time"),
    ("method.timer_decrement", -1, "method.timer_decrement"),
    ("method.name", "thesis-ch2", "method.name"),
    ("agents.a", DELETE, "agents.a"),  # b without a
    ("mapping.name", "ch5-random", "mapping.name"),
]

CH5_BAD = [
    ("formations", DELETE, "formations"),
    ("formations", {"points": [[0, 0]]}, "formations"),
    ("formations", [], "formations"),
    ("formation", {"points": [[0, 0]]}, "formation"),
    ("formations[1].probability", 0.5, "formations.probability"),
    ("formations[0].probability", -0.15, "formations[0].probability"),
    ("formations[0].probability", 1.5, "formations[0].probability"),
    ("formations[0].probability", DELETE, "formations[0].probability"),
    ("formations[2].points", [[0, 0]], "formations[2].points"),
    ("formations[2].points", DELETE, "formations[2].points"),
    ("formations[3].points[4]", [21, -18], "formations[3].points[4]"),
    ("formations[0].weight", 1, "formations[0].weight"),
    ("formations[1].name", "F1", "formations[1].name"),
    ("formations[1].name", DELETE, "formations[1].name"),
    ("method.name", "thesis-ch2", "method.name"),
    ("method.mu", 1.0, "method.mu"),
    ("method.mu", 0, "method.mu"),
    ("method.epsilon", 0, "method.epsilon"),
    ("method.kappa", 0, "method.kappa"),
    ("method.eta", 1.5, "method.eta"),
    ("method.max_iter", 0, "method.max_iter"),
    ("method.lambda", 0.5, "method.lambda"),
    ("mapping.initial", [1, 2, 3, 4, 5], "mapping.initial"),
    ("mapping.kappa", 3, "mapping.kappa"),  # conflicts with method.kappa = 10
    ("mapping.name", "adaptive", "mapping.name"),
    ("reference.positions", [[0, 0], [1, 1]], "reference.positions"),
    ("agents.r[1]", 0, "agents.r[1]"),
    ("agents.x[1]", 23, "agents"),  # circles 1 and 2 overlap
]

CH5_NLP_BAD = [
    ("method.objective", "max", "method.objective"),
    ("method.clearance", -0.1, "method.clearance"),
    ("method.free_headings", "yes", "method.free_headings"),
    ("method.n_starts", 0, "method.n_starts"),
    ("method.tol", 0, "method.tol"),
    ("method.kappa", 10, "method.kappa"),
]

SAFETY_BAD = [
    ("method.nominal", "pid", "method.nominal"),
    ("method.nominal_params.gain", -1, "method.nominal_params.gain"),
    ("method.nominal_params.R_sen", 3, "method.nominal_params.R_sen"),
    ("method.nominal_params", 3, "method.nominal_params"),
    ("method.d_safe", 0, "method.d_safe"),
    ("method.u_max", 0, "method.u_max"),
    ("method.omega_max_deg", -1, "method.omega_max_deg"),
    ("method.gamma", 20.0, "method.gamma"),  # gamma * dt > 1
]


def _ch2_random():
    return mutate(base_doc("ch2-example1"), "mapping", {"name": "random", "eta": 5})


def _ch5_nlp():
    d = base_doc("ch5-example2-F1")
    d["method"] = {"name": "nlp"}
    del d["mapping"]
    return d


def _safety():
    d = base_doc("ch2-example1")
    d["method"] = {"name": "safety-filter", "nominal": "proportional", "nominal_params": {"gain": 2.0}}
    return d


CASES = (
    [("ch2", base_doc("ch2-example1"), *c) for c in CH2_BAD]
    + [("ch2-random", _ch2_random(), *c) for c in CH2_RANDOM_BAD]
    + [("ch4", base_doc("ch4-example1"), *c) for c in CH4_BAD]
    + [("ch5", base_doc("ch5-example2-F1"), *c) for c in CH5_BAD]
    + [("ch5-nlp", _ch5_nlp(), *c) for c in CH5_NLP_BAD]
    + [("safety", _safety(), *c) for c in SAFETY_BAD]
)


@pytest.mark.parametrize("case", [c[1:] for c in CASES], ids=[f"{c[0]}:{c[2]}={c[3] if c[3] is not DELETE else 'DELETE'}" for c in CASES])
def test_bad_file_names_file_and_key(case, tmp_path):
    doc, key, value, expected_key = case
    good = tmp_path / "good.toml"
    good.write_text(to_toml(doc))
    load_problem(good)  # the unmutated document is valid
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(mutate(doc, key, value)))
    with pytest.raises(ProblemFileError) as info:
        load_problem(bad)
    exc = info.value
    assert isinstance(exc, ValueError)
    assert exc.key == expected_key
    msg = str(exc)
    assert msg.startswith(str(bad) + ": ")
    assert f"[{expected_key}]" in msg
    assert "\n" not in msg


def test_base_documents_are_valid():
    for _, doc, *_ in CASES[:1]:
        assert problem_from_dict(doc).name == "ch2-example1"
    assert problem_from_dict(_ch2_random()).mapping.eta == 5
    assert problem_from_dict(_ch5_nlp()).mapping.name == "exact"
    p = problem_from_dict(_safety())
    assert p.method.nominal_params.gain == 2.0


@pytest.mark.parametrize(
    "text,line",
    [
        ("[problem]\nname = \"x\"\nkind = \n", 3),
        ("[problem]\nname = \"x\"\nname = \"y\"\n", 3),
        ("[problem\nname = \"x\"\n", 1),
        ("[problem]\nname = 'x'\n[agents]\nx = [1, 2,, 3]\n", 4),
    ],
)
def test_toml_syntax_error_is_one_line_with_file_and_line(tmp_path, text, line):
    f = tmp_path / "syntax.toml"
    f.write_text(text)
    with pytest.raises(ProblemFileError) as info:
        load_problem(f)
    msg = str(info.value)
    assert msg.startswith(f"{f}: invalid TOML")
    assert f"line {line}" in msg
    assert "\n" not in msg
    assert info.value.key == "toml"


def test_unreadable_files(tmp_path):
    with pytest.raises(ProblemFileError, match="no such file"):
        load_problem(tmp_path / "missing.toml")
    with pytest.raises(ProblemFileError, match="directory"):
        load_problem(tmp_path)
    f = tmp_path / "latin1.toml"
    f.write_bytes("[problem]\nname = \"caf\xe9\"\n".encode("latin-1"))
    with pytest.raises(ProblemFileError, match="UTF-8"):
        load_problem(f)


def test_loads_problem_names_string():
    with pytest.raises(ProblemFileError) as info:
        loads_problem("[problem]\nname = 'x'\nkind = 'formation'\n")
    assert str(info.value).startswith("<string>: [agents]")
    with pytest.raises(ProblemFileError) as info:
        loads_problem("[problem]\nname = 'x'\nkind = 'formation'\n", path="inline.toml")
    assert str(info.value).startswith("inline.toml: ")


def test_point_agents_only_for_special_formations():
    d = base_doc("ch2-example1")
    del d["agents"]["a"], d["agents"]["b"]
    with pytest.raises(ProblemFileError) as info:
        problem_from_dict(d, path="p.toml")
    assert info.value.key == "agents"
    d5 = base_doc("ch5-example1-F1")
    d5["agents"]["x"][1] = d5["agents"]["x"][0]
    d5["agents"]["y"][1] = d5["agents"]["y"][0]
    with pytest.raises(ProblemFileError, match="coincide"):
        problem_from_dict(d5, path="p.toml")


def test_scalars_broadcast_to_all_agents():
    d = base_doc("ch5-example2-F1")
    d["agents"]["r"] = 1.5
    d["agents"]["heading_deg"] = 90
    p = problem_from_dict(d)
    np.testing.assert_array_equal(p.agents.r, np.full(5, 1.5))
    np.testing.assert_allclose(p.agents.headings, np.full(5, np.pi / 2))


def test_t_ref_drawn_from_seed_when_absent():
    d = base_doc("ch4-example1")
    del d["method"]["T_ref"]
    p1, p2 = problem_from_dict(d), problem_from_dict(d)
    assert p1.method.T_ref == p2.method.T_ref
    t = np.array(p1.method.T_ref)
    assert t.shape == (10,) and np.all((t > 0) & (t < 1))
    d["problem"]["seed"] = 1
    assert problem_from_dict(d).method.T_ref != p1.method.T_ref


def test_special_mapping_defaults():
    p = thesis("ch5-example3-F1")
    assert p.mapping == MappingParams(name="ch5-random", eta=5, kappa=10)
    d = base_doc("ch5-example3-F1")
    del d["mapping"]
    assert problem_from_dict(d).mapping.name == "ch5-random"
    d["method"]["kappa"] = 7
    assert problem_from_dict(d).mapping.kappa == 7


# ---------------------------------------------------------------------------
# agents and Assumption 3
# ---------------------------------------------------------------------------

def test_agents_ellipses():
    p = thesis("ch2-example1")
    E = p.agents.ellipses()
    assert isinstance(E, EllipseArray) and len(E) == 5
    np.testing.assert_array_equal(E.centers, p.agents.positions)
    np.testing.assert_array_equal(E.a, [5, 6, 4, 6, 7])
    c = thesis("ch5-example2-F1").agents.ellipses()
    np.testing.assert_array_equal(c.a, c.b)
    np.testing.assert_array_equal(c.a, [2, 3, 4, 3, 2])
    with pytest.raises(ValidationError):
        thesis("ch5-example1-F1").agents.ellipses()
    with pytest.raises(ValueError):
        p.agents.positions[0, 0] = 1.0  # read-only


def _circles(gap):
    # two circles of radii 1 and 2 whose exact distance is `gap`
    return Agents(positions=[[0.0, 0.0], [3.0 + gap, 0.0]], headings=[0.0, 0.0], shape="circle", r=[1.0, 2.0])


def test_separation_check_rejects_overlap_and_contact():
    for gap in (-0.5, 0.0, CONTACT_TOL / 2):
        with pytest.raises(ProblemFileError) as info:
            check_initial_separation(_circles(gap), path="c.toml")
        assert info.value.key == "agents" and info.value.value == [0, 1]
        assert "[0] and [1]" in str(info.value)


def _stacked(gap):
    # two equal ellipses (a = 2, b = 1) translated along the minor axis: distance `gap`,
    # while their bounding discs (radius 2) overlap
    return Agents(positions=[[0.0, 0.0], [0.0, 2.0 + gap]], headings=[0.0, 0.0], shape="ellipse", a=[2.0, 2.0], b=[1.0, 1.0])


def test_separation_check_accepts_separated_pairs():
    gap = 0.25
    d_exact = check_initial_separation(_stacked(gap))
    assert math.isclose(d_exact, gap, rel_tol=1e-7)
    agents = _stacked(gap)
    d_sampled = sampled_pair_distances(agents.ellipses(), np.array([[0, 1]]))[0]
    assert 0 < d_sampled <= d_exact  # an independent lower bound
    assert gap - d_sampled < 0.05
    far = Agents(positions=[[0.0, 0.0], [50.0, 0.0]], headings=[0.0, 0.0], shape="circle", r=[1.0, 2.0])
    assert check_initial_separation(far) == math.inf


def test_sampled_distances_never_accept_overlap():
    """Nested and thin crossings are caught by containment or the error bound."""
    E = EllipseArray([[0, 0], [0.1, 0], [0, 0], [10, 0], [0, 0]], [5, 1, 5, 5, 0.2], [3, 0.5, 0.05, 0.05, 0.2], [0, 0.3, 0, 0, 0])
    pairs = np.array([[0, 1], [2, 3], [2, 4]])
    # 0-1 nested; 2-3 touch at (5, 0); 2-4: a small circle on a needle
    d = sampled_pair_distances(E, pairs, samples=64)
    assert np.all(d == 0)


# ---------------------------------------------------------------------------
# round trip and overrides
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("path", ALL_FILES, ids=lambda p: str(p.relative_to(PROBLEMS)))
def test_round_trip(path, tmp_path):
    p = load_problem(path)
    out = dump_problem(p, tmp_path / "out.toml")
    q = load_problem(out)
    assert q == p
    np.testing.assert_array_equal(q.agents.positions, p.agents.positions)
    np.testing.assert_array_equal(q.agents.headings, p.agents.headings)
    assert q.method == p.method and q.mapping == p.mapping and q.stop == p.stop
    assert q.reference == p.reference
    assert dumps_problem(q) == dumps_problem(p)


def test_round_trip_generated_with_nested_params(tmp_path):
    p = problem_from_dict(_safety())
    q = load_problem(dump_problem(p, tmp_path / "s.toml"))
    assert q == p and q.method.nominal_params == p.method.nominal_params
    p2 = generate_problem("formation", 7, seed=3, method="thesis-ch3", mapping="adaptive")
    assert loads_problem(dumps_problem(p2)) == p2


def test_equality_sees_changes():
    p = thesis("ch2-example1")
    assert p == thesis("ch2-example1")
    assert p != thesis("ch2-example2")
    d = base_doc("ch2-example1")
    d["agents"]["x"][0] = 3.5
    assert problem_from_dict(d) != p


def test_overrides():
    d = base_doc("ch2-example1")
    d2 = apply_overrides(d, overrides=["method.zeta=0.4", "agents.x[0]=2.5", "stop.max_time=10", "problem.title=hello world"])
    p = problem_from_dict(d2)
    assert p.method.zeta == 0.4 and p.agents.positions[0, 0] == 2.5
    assert p.stop.max_time == 10 and p.title == "hello world"
    assert d["method"]["zeta"] == 0.3  # the input is not modified
    p3 = problem_from_dict(apply_overrides(d, method="thesis-ch3"))
    assert p3.method_name == "thesis-ch3"
    assert (p3.method.R_sen, p3.method.R_avo, p3.method.d_stop) == (9.0, 5.0, 0.1)  # shared keys kept
    assert p3.method.sigma == 0.1  # default
    d5 = base_doc("ch5-example2-F1")
    p5 = problem_from_dict(apply_overrides(d5, overrides=["formations[0].probability=0.25", "formations[2].probability=0.25"]))
    assert p5.probabilities.tolist() == [0.25, 0.3, 0.25, 0.2]
    with pytest.raises(ProblemFileError) as info:
        apply_overrides(d, overrides=["zeta"], path="f.toml")
    assert info.value.key == "--set"
    with pytest.raises(ProblemFileError):
        apply_overrides(d, overrides=["zeta=1"], path="f.toml")
    with pytest.raises(ProblemFileError):
        apply_overrides(d, overrides=["agents.x[9]=1"], path="f.toml")
    with pytest.raises(ProblemFileError) as info:
        apply_overrides(d, method="thesis-ch7", path="f.toml")
    assert info.value.key == "--method"
    with pytest.raises(ProblemFileError) as info:
        load_problem(THESIS_DIR / "ch2-example1.toml", overrides=["method.zeta=2"])
    assert info.value.key == "method.zeta" and "ch2-example1.toml" in str(info.value)


# ---------------------------------------------------------------------------
# generated families
# ---------------------------------------------------------------------------

GEN_CASES = [
    ("formation", 12, 0, {}),
    ("formation", 30, 5, {"shape": "circle"}),
    ("formation", 9, 2, {"size": (0.5, 4.0), "aspect": (0.1, 0.4), "gap": 0.2}),
    ("event_triggered", 8, 1, {}),
    ("special_formation", 10, 3, {}),
    ("special_formation", 15, 4, {"shape": "circle", "n_formations": 2}),
    ("special_formation", 6, 7, {"shape": "point"}),
]


@pytest.mark.parametrize("kind,n,seed,opts", GEN_CASES)
def test_generated_problems_are_feasible(kind, n, seed, opts):
    p = generate_problem(kind, n, seed=seed, **opts)
    assert p.kind == kind and p.n == n and p.seed == seed
    gap = opts.get("gap", 1.0)
    R = p.agents.bounding_radii
    pos = p.agents.positions
    dd = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(n, 1)]
    assert dd.min() > 0
    if p.agents.shape != "point":
        a, b = p.agents.semi_axes
        overlap, min_gap = _sampled_overlap(pos, a, b, p.agents.headings, samples=400)
        assert not overlap and min_gap > 0
    # formation points spaced for the largest agent: any assignment is overlap-free
    forms = p.formations if p.formations is not None else (p.formation,)
    for F in forms:
        assert F.shape == (n, 2)
        fd = np.linalg.norm(F[:, None] - F[None], axis=-1)[np.triu_indices(n, 1)]
        assert fd.min() >= 2 * R.max() + gap - 1e-3
    if p.probabilities is not None:
        assert np.all(p.probabilities > 0) and abs(p.probabilities.sum() - 1) <= 1e-9


def test_generated_special_formations_overlap_each_other():
    p = generate_problem("special_formation", 20, seed=0)
    boxes = [(F.min(0), F.max(0)) for F in p.formations]
    lo = np.max([b[0] for b in boxes[:2]], axis=0)
    hi = np.min([b[1] for b in boxes[:2]], axis=0)
    assert np.all(hi > lo)  # the regions of F^1 and F^2 intersect


def test_generation_is_deterministic():
    for kind, n, seed, opts in GEN_CASES:
        assert generate_problem(kind, n, seed=seed, **opts) == generate_problem(kind, n, seed=seed, **opts)
        assert generate_problem(kind, n, seed=seed, **opts) != generate_problem(kind, n, seed=seed + 1, **opts)


def test_generator_rejects_bad_options():
    with pytest.raises(ValidationError):
        generate_problem("swarm", 5, seed=0)
    with pytest.raises(ValidationError):
        generate_problem("formation", 0, seed=0)
    with pytest.raises(ValidationError):
        generate_problem("formation", 5, seed=0, colour="red")
    with pytest.raises(ValidationError):
        generate_problem("formation", 5, seed=0, shape="point")
    with pytest.raises(ValidationError):
        generate_problem("formation", 5, seed=-1)


def test_committed_generated_files_match_the_generator():
    spec = importlib.util.spec_from_file_location("regenerate", PROBLEMS / "generated" / "regenerate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for stem in mod.FAMILIES:
        path = PROBLEMS / "generated" / f"{stem}.toml"
        assert load_problem(path) == mod.generate(stem)
        assert path.read_text() == dumps_problem(mod.generate(stem))


def test_problem_to_dict_uses_file_conventions():
    d = problem_to_dict(thesis("ch2-example1"))
    assert d["mapping"]["initial"] == [3, 1, 2, 5, 4]
    assert d["agents"]["heading_deg"] == [0, 37, 111, 154, 97]
    assert d["method"]["gamma_deg"] == 1
    assert "gamma" not in d["method"]


# ---------------------------------------------------------------------------
# the README documents a loadable format
# ---------------------------------------------------------------------------

def test_readme_examples_load():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Problem files"):]
    m = re.search(r"\n## ", section[3:])
    if m:
        section = section[: m.start() + 3]
    blocks = re.findall(r"```toml\n(.*?)```", section, flags=re.S)
    assert len(blocks) >= 2
    for block in blocks:
        p = loads_problem(block, path="README.md")
        assert p.name
    # the documented error line is the real one
    line = re.search(r"\n(problems/bad.toml: .*)\n", section).group(1)
    d = apply_overrides(base_doc("ch4-example1"), overrides=["method.alpha=0.4"])
    with pytest.raises(ProblemFileError) as info:
        problem_from_dict(d, path="problems/bad.toml")
    assert str(info.value) == line
