"""A solver distribution of deliberately faulty and hostile solvers, for the reliability tests.

The tests install it by putting this folder's parent on ``PYTHONPATH`` next to a generated
``ccsbench_hostile-0.1.dist-info`` whose entry points are ``hostile = ccsbench_hostile.plugin`` and
``hostile-broken = ccsbench_hostile.broken`` (the latter fails to import).
"""
