"""The ccsbench conformance kit on ``chance-constrained`` (CCS only)."""

from ccsbench_core.testing import ccs_problem, conformance_tests

# The planner makes no tree search: its only generative simulations are the VOI outcomes, at most
# tree_queries per decision (voi_samples per configuration, capped by the budget), so one gen call per query.
TestChanceConstrainedConformance = conformance_tests(
    "chance-constrained",
    problems=[ccs_problem(max_steps=10)],
    overrides={"belief_particles": 30, "samples_per_iteration": 30, "voi_samples": 2, "horizon": 10},
    gen_per_query=1,
    gen_allowance=0,
)
