"""The ccsbench conformance kit, run on both baselines."""

from ccsbench_core.testing import ccs_problem, conformance_tests

# random: legal actions come from a shadow state advanced by one gen call per action.
TestRandomConformance = conformance_tests("random")

# fixed-schedule is CCS-only; it plans nothing, but its safety test makes up to
# safety_samples x (number of rates) = 10 x 2 gen calls per decision, whatever tree_queries says.
TestFixedScheduleConformance = conformance_tests(
    "fixed-schedule",
    problems=[ccs_problem(max_steps=10)],
    overrides={"belief_particles": 30, "samples_per_iteration": 30},
    gen_per_query=0,
    gen_allowance=20,
)
