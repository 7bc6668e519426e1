"""How fast a vehicle drives each edge of the network (docs/PROBLEM.md "Speeds").

A *speed profile* is what sets a vehicle's travel times: its transfer speed, its speed inside a
plot (``field_speed``) and the caps per road class. An edge's time is its length over its speed:

- a road: ``min(transfer speed, the class's cap, the way's maxspeed)``;
- a headland ring, a working area's edge, a corridor (a line driven without working) and the
  part of a straight edge inside a plot (an entrance's connector, a free-travel edge across a
  headland): the field speed;
- the rest of a straight edge (cross-country, or free travel between plots): the transfer speed.

Vehicles with equal profiles share their time tables (:mod:`farmroute.problem.build`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from farmroute.geometry.network import EDGE_CHAIN, EDGE_CORRIDOR, Network

KMH_TO_MPS = 1000.0 / 3600.0
FARM_CLASS = "farm"  # a field file's road without a class


@dataclass(frozen=True)
class SpeedProfile:
    transfer_mps: float
    field_mps: float
    road_caps_mps: tuple[tuple[str, float], ...] = ()  # road class -> cap

    def road_mps(self, highway: str | None, maxspeed_kmh: float | None) -> float:
        """The speed on a road of class ``highway`` ("" or None: a farm road) with speed limit
        ``maxspeed_kmh`` (None: none)."""
        caps = dict(self.road_caps_mps)
        v = min(self.transfer_mps, caps.get(highway or FARM_CLASS, np.inf))
        if maxspeed_kmh is not None and maxspeed_kmh > 0:
            v = min(v, float(maxspeed_kmh) * KMH_TO_MPS)
        return float(v)

    def uniform_on(self, net: Network) -> bool:
        """Every edge of ``net`` at the transfer speed (then a leg's time is its length over it):
        the field speed is the transfer speed and no road of the network is slower."""
        if self.field_mps != self.transfer_mps:
            return False
        roads = {(h, ms) for h, ms in zip(net.chain_highway, net.chain_maxspeed_kmh) if h is not None}
        return all(self.road_mps(h, ms) >= self.transfer_mps for h, ms in roads)


def edge_speed_class(net: Network) -> np.ndarray:
    """(E,) per edge: 1 inside a plot, 0 a straight edge (split by ``edge_inside_m``), 2 a road."""
    out = np.zeros(len(net.edge_u), dtype=np.int8)
    chain = net.edge_kind == EDGE_CHAIN
    c = net.edge_chain
    road = np.array([net.chain_highway[int(x)] is not None if x >= 0 else False for x in c], dtype=bool)
    out[(chain & ~road) | (net.edge_kind == EDGE_CORRIDOR)] = 1
    out[chain & road] = 2
    return out


def edge_times_s(net: Network, profile: SpeedProfile) -> np.ndarray:
    """(E,) seconds to drive each edge of ``net`` with ``profile``."""
    length = net.edge_length_m
    cls = edge_speed_class(net)
    t = np.empty(len(length))
    inside = net.edge_inside_m if len(net.edge_inside_m) == len(length) else np.zeros(len(length))
    straight = cls == 0
    t[straight] = inside[straight] / profile.field_mps + (length[straight] - inside[straight]) / profile.transfer_mps
    t[cls == 1] = length[cls == 1] / profile.field_mps
    roads = np.flatnonzero(cls == 2)
    if len(roads):
        chain_mps = np.array(
            [
                np.nan if h is None else profile.road_mps(h, ms)
                for h, ms in zip(net.chain_highway, net.chain_maxspeed_kmh)
            ]
        )
        t[roads] = length[roads] / chain_mps[net.edge_chain[roads]]
    return t


def edge_metres_by_speed(net: Network) -> tuple[np.ndarray, list]:
    """Each edge's metres split by what sets their speed: (C, E) metres and, per row, the
    speed's key — ``"field"``, ``"transfer"`` or a road's (class, maxspeed) — so that an edge's
    time for a profile is the sum over rows of its metres over :func:`speed_of` (with one row
    per edge it is :func:`edge_times_s`' sum term for term)."""
    length = net.edge_length_m
    cls = edge_speed_class(net)
    inside = net.edge_inside_m if len(net.edge_inside_m) == len(length) else np.zeros(len(length))
    field = np.where(cls == 0, inside, np.where(cls == 1, length, 0.0))
    transfer = np.where(cls == 0, length - inside, 0.0)
    rows, keys = [field, transfer], ["field", "transfer"]
    roads = np.flatnonzero(cls == 2)
    if len(roads):
        chain_key = [None if h is None else (h, ms) for h, ms in zip(net.chain_highway, net.chain_maxspeed_kmh)]
        per_edge = [chain_key[int(c)] for c in net.edge_chain[roads]]
        for key in dict.fromkeys(per_edge):
            row = np.zeros(len(length))
            on = roads[[k == key for k in per_edge]]
            row[on] = length[on]
            rows.append(row)
            keys.append(key)
    return np.array(rows), keys


def speed_of(profile: SpeedProfile, key) -> float:
    """The speed of ``profile`` on the metres of row ``key`` of :func:`edge_metres_by_speed`."""
    if key == "field":
        return profile.field_mps
    if key == "transfer":
        return profile.transfer_mps
    return np.nan if key is None else profile.road_mps(*key)
