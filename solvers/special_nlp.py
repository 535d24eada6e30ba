"""Special formation as a constrained NLP (casadi + ipopt), objective "sum", clearance 0.2."""

from optformation.reconfiguration import special_formation

TASK = "special_formation"
NAME = "NLP (sum)"
ROLE = "optimisation"


def _agents(problem):
    return problem.agents.positions if problem.agents.shape == "point" else problem.agents.ellipses()


def solve(problem):
    res = special_formation(_agents(problem), problem.formations, problem.probabilities,
                            objective="sum", method="nlp", clearance=0.2, seed=problem.seed)
    return res.positions, res.headings
