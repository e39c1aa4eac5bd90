"""The ccsbench application: the `ccsbench` CLI, the leaderboard (runner, sandbox, agent protocol, results
store, ranking, reports), pictures, the Gymnasium env and solver scaffolding, on top of ``ccsbench_core``
(see docs/architecture.md)."""
