"""Special formation as a constrained NLP (casadi + ipopt), objective "sum", the default gap d_safe (0.2)."""

from optformation.reconfiguration import special_formation

TASK = "special_formation"
NAME = "NLP (sum)"
ROLE = "optimisation"


def _agents(problem):
    return problem.agents.positions if problem.agents.shape == "point" else problem.agents.ellipses()


def solve(problem):
    # d_safe: the default of optformation.params.SpecialNLPParams (the thesis's epsilon, 0.2)
    res = special_formation(_agents(problem), problem.formations, problem.probabilities,
                            method="nlp", objective="sum", seed=problem.seed)
    return res.positions, res.headings
