"""The ccsbench application: the `ccsbench` CLI, the leaderboard (runner, sandbox, agent protocol, results
store, ranking, reports), pictures, the Gymnasium env and solver scaffolding, on top of ``ccsbench_core``
(see docs/architecture.md)."""

__all__ = ["load_episodes", "load_steps"]


def __getattr__(name: str):  # the tables API, loaded on first use (``import leaderboard`` stays light)
    if name in __all__:
        from leaderboard import export

        return getattr(export, name)
    raise AttributeError(f"module 'leaderboard' has no attribute {name!r}")
