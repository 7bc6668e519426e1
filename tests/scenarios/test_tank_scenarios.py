"""Scenario sets with tanks: the same farms as without, the tanks in their ranges, read back."""

from __future__ import annotations

import numpy as np
import yaml

from farmroute.scenarios.dataset import Dataset, generate_set
from farmroute.scenarios.generator import SERVICE_MIN, SHIFT_H, TANK_RANGES, ScenarioSpec


def test_a_set_with_tanks_has_the_same_farms_and_its_tanks_read_back(tmp_path):
    spec = ScenarioSpec(plots=(2, 3), vehicles=(2, 3), headland="last")
    generate_set(tmp_path / "plain", 2, 5, spec, workers=1)
    generate_set(
        tmp_path / "tanks",
        2,
        5,
        ScenarioSpec(plots=(2, 3), vehicles=(2, 3), headland="last", capacity="apply"),
        workers=1,
    )
    plain, tanks = Dataset(tmp_path / "plain" / "dataset.npz"), Dataset(tmp_path / "tanks" / "dataset.npz")
    r = TANK_RANGES["apply"]
    for i in range(2):
        a, b = plain.graph(i), tanks.graph(i)
        assert a.resources is None and b.resources is not None
        np.testing.assert_array_equal(a.D, b.D)  # the tanks' random stream leaves the farm alone
        res = b.resources
        fleet = yaml.safe_load((tmp_path / "tanks" / "scenarios" / f"{i:04d}" / "fleet.yaml").read_text())
        op = fleet["operation"]
        assert r["rate_per_ha"][0] <= op["rate_per_ha"] <= r["rate_per_ha"][1]
        assert SERVICE_MIN[0] <= op["service_time_min"] <= SERVICE_MIN[1]
        for v, cap, shift in zip(fleet["vehicles"], res.capacity, res.shift_s):
            assert r["capacity"][0] <= v["capacity"] == cap <= r["capacity"][1]
            assert SHIFT_H[0] <= v["shift_h"] <= SHIFT_H[1] and shift == v["shift_h"] * 3600
        # demand = rate x width x length (the dataset's lengths are float32)
        want = op["rate_per_ha"] / 1e4 * b.working_width_m * b.length_m
        np.testing.assert_allclose(res.demand, want, rtol=1e-5, atol=1e-3)  # demand kept at 3 decimals
        assert res.n_points >= 1
