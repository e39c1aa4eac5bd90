"""The physics kit's properties on the built-in physics, over the paper's prior and random surfaces.

Every property is defined once, in :mod:`ccsbench_core.physics_kit.properties`; this module runs all of
them, one ``TestPhysics::test_<property>[family]`` each, under the loaded hypothesis profile
(``HYPOTHESIS_PROFILE=ci``: 500 examples per property and family).
"""

from __future__ import annotations

from ccsbench_core.physics_kit import CONTRACT, INDEPENDENT, PROPERTIES, SPILLPOINT, physics_tests

TestPhysics = physics_tests(implementation=SPILLPOINT)


def test_every_property_says_what_it_checks_and_every_contract_has_an_independent_twin():
    """Docstrings mark the kind; a contract's twins exist, are independent and are named in its docstring."""
    for prop in PROPERTIES.values():
        doc = " ".join((prop.check.__doc__ or "").split())
        if prop.kind == CONTRACT:
            assert "API contract" in doc, prop.name
            assert prop.twins, prop.name
            for twin in prop.twins:
                assert PROPERTIES[twin].kind == INDEPENDENT, (prop.name, twin)
                assert f"``{twin}``" in doc, (prop.name, twin)
        else:
            assert prop.kind == INDEPENDENT and "Independent check" in doc, prop.name
