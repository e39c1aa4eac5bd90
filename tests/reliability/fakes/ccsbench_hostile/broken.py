"""An entry point that fails to import: its plugin is recorded as broken, every other one works."""

raise ImportError("ccsbench_hostile.broken: a dependency of this plugin is missing (deliberately)")
