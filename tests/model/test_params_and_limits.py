"""The perturbed parameter table (a NAO as built) and the joint-target guard."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nao_lab.errors import ConfigError
from nao_lab.model.limits import TargetGuard
from nao_lab.model.params import perturbed_params, robot_params

NOMINAL = robot_params("V6")


def test_perturbed_lengths_stay_within_the_range_and_nothing_else_changes():
    table = perturbed_params(NOMINAL, np.random.default_rng(0), link_scale_range=0.02)
    ratios = []
    for nominal, perturbed in zip(NOMINAL.joints, table.joints):
        assert replace(perturbed, origin_xyz_m=nominal.origin_xyz_m) == nominal  # axes, limits, names as documented
        a, b = np.array(nominal.origin_xyz_m), np.array(perturbed.origin_xyz_m)
        if np.linalg.norm(a) > 0:
            ratio = np.linalg.norm(b) / np.linalg.norm(a)
            np.testing.assert_allclose(b, ratio * a, rtol=1e-12)  # the direction is kept
            ratios.append(ratio)
        else:
            np.testing.assert_array_equal(b, 0.0)
    ratios.append(table.sole_below_ankle_m / NOMINAL.sole_below_ankle_m)
    ratios = np.array(ratios)
    assert np.all(np.abs(ratios - 1.0) <= 0.02)
    assert np.std(ratios) > 0.005  # one draw per length, not one for all
    assert table.links == NOMINAL.links


def test_perturbation_is_the_generators():
    a = perturbed_params(NOMINAL, np.random.default_rng(3))
    b = perturbed_params(NOMINAL, np.random.default_rng(3))
    c = perturbed_params(NOMINAL, np.random.default_rng(4))
    assert a == b and a != c
    assert perturbed_params(NOMINAL, np.random.default_rng(3), link_scale_range=0.0) == NOMINAL
    with pytest.raises(ConfigError):
        perturbed_params(NOMINAL, np.random.default_rng(3), link_scale_range=1.5)


def test_the_guard_clamps_replaces_non_finite_and_limits_the_rate():
    guard = TargetGuard(("a", "b"), np.array([-1.0, -1.0]), np.array([1.0, 1.0]), velocity_limit_rad_s=np.array([1.0, 1.0]))
    guard.reset(np.array([0.0, 0.5]))
    out = guard(np.array([3.0, np.nan]))
    np.testing.assert_array_equal(out.positions_rad, [1.0, 0.5])
    assert out.clamped == ("a",) and out.non_finite == ("b",)
    out = guard(np.array([-1.0, 0.5]), dt_s=0.1)
    np.testing.assert_allclose(out.positions_rad, [0.9, 0.5])
