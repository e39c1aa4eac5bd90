"""Bad input to the spillpoint API: a ValueError whose message starts with the argument's name and says
what is accepted."""

from __future__ import annotations

import numpy as np
import pytest

from ccsbench_core.spillpoint import (
    FillCurve,
    capacity,
    capacity_batch,
    inject,
    inject_batch,
    observe_batch,
    paper_surface,
    paper_surfaces,
)

X, H = paper_surface(0.15, 0.3, 0.25)
GOOD = dict(x=X, h=H, x_inj=0.5, volume=0.05, porosity=1.0)


def _inject(**changes):
    return inject(**{**GOOD, **changes})


def _capacity(**changes):
    args = {**GOOD, **changes}
    return capacity(args["x"], args["h"], args["x_inj"], args["porosity"])


def _fill_curve(**changes):
    args = {**GOOD, **changes}
    return FillCurve(args["x"], args["h"], args["x_inj"])


def _inject_batch(**changes):
    args = {**GOOD, **changes}
    return inject_batch(args["x"], np.atleast_2d(args["h"]), args["x_inj"], args["volume"], args["porosity"])


def _capacity_batch(**changes):
    args = {**GOOD, **changes}
    return capacity_batch(args["x"], np.atleast_2d(args["h"]), args["x_inj"], args["porosity"])


SURFACE_CASES = {
    "x decreasing": (dict(x=X[::-1].copy()), "x", "strictly increasing"),
    "x repeated node": (dict(x=np.concatenate([X[:10], X[9:-1]])), "x", "strictly increasing"),
    "x with NaN": (dict(x=np.where(np.arange(51) == 7, np.nan, X)), "x", "finite"),
    "x with inf": (dict(x=np.where(np.arange(51) == 50, np.inf, X)), "x", "finite"),
    "two nodes": (dict(x=X[:2], h=H[:2], x_inj=0.01), "x", "at least 3"),
    "length mismatch": (dict(h=H[:-1]), "h", "51 heights"),
    "h with NaN": (dict(h=np.where(np.arange(51) == 3, np.nan, H)), "h", "finite"),
    "h with -inf": (dict(h=np.where(np.arange(51) == 3, -np.inf, H)), "h", "finite"),
    "x_inj at the left end": (dict(x_inj=0.0), "x_inj", "open interval"),
    "x_inj at the right end": (dict(x_inj=1.0), "x_inj", "open interval"),
    "x_inj outside": (dict(x_inj=1.5), "x_inj", "open interval"),
    "x_inj NaN": (dict(x_inj=np.nan), "x_inj", "(finite|open interval)"),
}


@pytest.mark.parametrize("call", [_inject, _capacity, _fill_curve, _inject_batch, _capacity_batch])
@pytest.mark.parametrize(("changes", "name", "accepted"), SURFACE_CASES.values(), ids=SURFACE_CASES.keys())
def test_bad_surface_or_injector(call, changes, name, accepted):
    with pytest.raises(ValueError, match=rf"^{name}: .*{accepted}"):
        call(**changes)


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        (dict(volume=-1e-12), "volume"),
        (dict(volume=np.nan), "volume"),
        (dict(volume=np.inf), "volume"),
        (dict(porosity=0.0), "porosity"),
        (dict(porosity=-0.5), "porosity"),
        (dict(porosity=np.nan), "porosity"),
    ],
)
def test_bad_volume_or_porosity(changes, name):
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        _inject(**changes)
    if name == "porosity":
        with pytest.raises(ValueError, match=r"^porosity: expected a value > 0|^porosity: expected a finite"):
            _capacity(**changes)
    fc = _fill_curve()
    args = {**GOOD, **changes}
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        fc.plume(args["volume"], args["porosity"])
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        fc.thickness(args["volume"], args["porosity"], X)


@pytest.mark.parametrize(
    ("changes", "name"),
    [(dict(volume=-1.0), "volumes"), (dict(volume=np.nan), "volumes"), (dict(porosity=0.0), "porosities")],
)
def test_bad_batch_values(changes, name):
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        _inject_batch(**changes)
    if name == "porosities":
        with pytest.raises(ValueError, match=rf"^{name}: expected"):
            _capacity_batch(**changes)
    args = {**GOOD, **changes}
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        observe_batch(X, H[None, :], 0.5, np.array([args["volume"]]), args["porosity"], np.array([0.5]))


def test_bad_observation_points():
    plume = _inject()
    for bad in (-0.1, 1.1, np.nan):
        with pytest.raises(ValueError, match=r"^x_obs: expected"):
            plume.observe(bad)
    with pytest.raises(ValueError, match=r"^x_obs: expected"):
        observe_batch(X, H[None, :], 0.5, np.array([0.05]), 1.0, np.array([0.5, 1.5]))


def test_bad_paper_parameters():
    for name in ("lobe", "center", "elev"):
        with pytest.raises(ValueError, match=rf"^{name}: expected a finite number"):
            paper_surface(**{"lobe": 0.1, "center": 0.2, "elev": 0.1, name: np.nan})
    with pytest.raises(ValueError, match=r"^params: expected"):
        paper_surfaces(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"^x: expected"):
        paper_surface(0.1, 0.2, 0.1, x=np.array([0.0, 0.5, 0.5, 1.0]))


def test_batch_rows_must_match_the_grid():
    with pytest.raises(ValueError, match=r"^h: expected 51 heights"):
        inject_batch(X, np.zeros((4, 50)), 0.5, 0.1, 1.0)
    with pytest.raises(ValueError, match=r"^x_inj: expected values in the open interval"):
        inject_batch(X, np.stack([H, H]), np.array([0.5, 0.0]), 0.1, 1.0)
