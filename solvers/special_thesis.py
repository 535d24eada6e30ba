"""The thesis's two-stage heuristic: Algorithm 10, then Theorem 3 (circles) or 4 (ellipses)."""

from optformation.reconfiguration import special_formation

TASK = "special_formation"
NAME = "thesis (Alg. 10 + Thm. 3/4)"
ROLE = "thesis baseline"


def solve(problem):
    # the thesis's parameters: the defaults of optformation.params.SpecialThesisParams (Section 5.5)
    agents = problem.agents.positions if problem.agents.shape == "point" else problem.agents.ellipses()
    res = special_formation(agents, problem.formations, problem.probabilities, method="thesis", seed=problem.seed)
    return res.positions, res.headings
