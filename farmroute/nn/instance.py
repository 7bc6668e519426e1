"""Task graphs → batched, padded, normalised tensors (and exact symmetry augmentations).

Node order inside the network: M start nodes, M end nodes, N task nodes — lines and headland
rounds, told apart by ``task_kind`` (``M``/``N`` are the batch's maxima; padded vehicles and tasks
are masked). Distances are divided by a per-instance
scale (the mean line-to-line distance) for the network; the environment computes costs from the
unscaled metres in float64.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from farmroute.plan.precedence import Precedence
from farmroute.problem.task_graph import TaskGraph


@dataclass(frozen=True)
class InstanceBatch:
    # network inputs (float32, scaled)
    line_feat: torch.Tensor  # (B, N, 3)  [cos θ, sin θ, l / scale]
    D: torch.Tensor  # (B, N, N, 2, 2) / scale
    O: torch.Tensor  # (B, M, N, 2) / scale
    E: torch.Tensor  # (B, M, N, 2) / scale
    veh_feat: torch.Tensor  # (B, M, 4)  [vw, vf, cw, cf], each / the instance's largest
    line_mask: torch.Tensor  # (B, N) bool, real lines
    veh_mask: torch.Tensor  # (B, M) bool, real vehicles
    cluster: torch.Tensor  # (B, 2M + N) long: start nodes 0, end nodes 1, lines 2 + plot index
    scale_m: torch.Tensor  # (B,) float64
    # exact figures for the costs (float64, SI)
    D_m: torch.Tensor
    O_m: torch.Tensor
    E_m: torch.Tensor
    length_m: torch.Tensor  # (B, N)
    work_speed_mps: torch.Tensor  # (B, M)
    transfer_speed_mps: torch.Tensor
    work_fuel_lps: torch.Tensor
    transfer_fuel_lps: torch.Tensor
    flipped: torch.Tensor  # (B, N) bool: entrances relabelled by augmentation (plans map back)
    fixed_line: torch.Tensor  # (B, M) long: the line forced as the vehicle's first task, −1 none
    fixed_entrance: torch.Tensor  # (B, M) long: its entrance
    # the task kinds and the headland precedence (farmroute.plan.precedence.Precedence)
    task_kind: torch.Tensor  # (B, N) long: 0 a line (or padding), 1 a headland round
    member: torch.Tensor  # (B, N) long: the group the task belongs to (others wait for it), -1 none
    waits_on: torch.Tensor  # (B, N) long: the group the task waits for, -1 none
    # tanks and shifts (farmroute.problem.task_graph.Resources; float64, SI; none: capacity and
    # shift inf, demand 0): what the environment's refills and day breaks are priced with
    demand: torch.Tensor  # (B, N) material of each task
    capacity: torch.Tensor  # (B, M) tank (inf: none)
    shift_s: torch.Tensor  # (B, M) longest day (inf: none)
    service_s: torch.Tensor  # (B,) a stop's time
    idle_fuel_lps: torch.Tensor  # (B, M)
    collect: torch.Tensor  # (B,) bool: the tank fills (unload before the end)
    via_m: torch.Tensor  # (B, N, N, 2, 2) D through the best service point
    start_via_m: torch.Tensor  # (B, M, N, 2) O through the best service point
    out_m: torch.Tensor  # (B, M, N, 2) from the yard, where a day after a break starts (O but in a replan)
    out_via_m: torch.Tensor  # (B, M, N, 2) out_m through the best service point
    end_via_m: torch.Tensor  # (B, M, N, 2) E through the best service point
    trip_m: torch.Tensor  # (B, N, 2) from an entrance to the best service point and back (a stop inside a task)
    used0: torch.Tensor  # (B, M) material in the tank since its last service at the start (a replan)
    tau0: torch.Tensor  # (B, M) time into the working day at the start (a replan)
    # travel times (float64 seconds, TaskGraph.travel) when some graph has its own (road and field
    # speeds): per speed profile like D_m / via_m / trip_m, per vehicle like O_m ... end_via_m; a
    # batch without them has P = 0 and its legs take metres / the transfer speed
    profile: torch.Tensor  # (B, M) long: each vehicle's profile
    D_s: torch.Tensor  # (B, P, N, N, 2, 2)
    O_s: torch.Tensor  # (B, M, N, 2)
    E_s: torch.Tensor  # (B, M, N, 2)
    via_s: torch.Tensor  # (B, P, N, N, 2, 2) through the service point via_m goes through
    start_via_s: torch.Tensor  # (B, M, N, 2)
    out_s: torch.Tensor  # (B, M, N, 2)
    out_via_s: torch.Tensor  # (B, M, N, 2)
    end_via_s: torch.Tensor  # (B, M, N, 2)
    trip_s: torch.Tensor  # (B, P, N, 2)
    field_mps: torch.Tensor  # (B, M): back along a task's worked part (a stop inside it)

    @property
    def timed(self) -> bool:
        """Whether the legs take the travel-time tables (else metres / the transfer speed)."""
        return self.D_s.shape[1] > 0

    @property
    def has_resources(self) -> bool:
        """Whether some instance has tanks or shifts (the environment prices refills and breaks)."""
        return bool(torch.isfinite(self.capacity).any() or torch.isfinite(self.shift_s).any())

    @property
    def batch_size(self) -> int:
        return self.line_feat.shape[0]

    @property
    def n_lines(self) -> int:
        return self.line_feat.shape[1]

    @property
    def n_vehicles(self) -> int:
        return self.veh_feat.shape[1]

    @property
    def n_nodes(self) -> int:
        return 2 * self.n_vehicles + self.n_lines

    def index(self, idx: torch.Tensor) -> InstanceBatch:
        """Rows ``idx`` of the batch (repeats allowed: multi-start, augmentation)."""
        return InstanceBatch(**{f.name: getattr(self, f.name).index_select(0, idx) for f in fields(self)})

    def lines_per_instance(self) -> torch.Tensor:
        return self.line_mask.sum(1)


def _scale(graph: TaskGraph) -> float:
    n = graph.n_lines
    if n > 1:
        off = ~np.eye(n, dtype=bool)
        s = float(graph.D[off].mean())
    else:
        s = float(np.concatenate([graph.O.ravel(), graph.E.ravel(), graph.length_m]).mean())
    s = max(s, float(graph.length_m.mean()) * 0.05, 1.0)
    return s if math.isfinite(s) else 1.0


def from_graphs(graphs: Sequence[TaskGraph], fixed_first: Sequence[dict | None] | None = None) -> InstanceBatch:
    """Pad and stack task graphs (mixed sizes allowed). ``fixed_first[i]`` maps vehicle →
    (line, entrance) forced as that vehicle's first task in graph i (replanning)."""
    if not graphs:
        raise ValueError("no task graphs")
    b = len(graphs)
    n = max(g.n_lines for g in graphs)
    m = max(g.n_vehicles for g in graphs)
    if any(g.n_lines == 0 for g in graphs):
        raise ValueError("a task graph without lines (nothing to decode)")
    D = np.zeros((b, n, n, 2, 2))
    O = np.zeros((b, m, n, 2))
    E = np.zeros((b, m, n, 2))
    length = np.zeros((b, n))
    heading = np.zeros((b, n))
    lm = np.zeros((b, n), dtype=bool)
    vm = np.zeros((b, m), dtype=bool)
    veh = np.ones((b, m, 4))  # padded vehicles: harmless positive values
    cluster = np.zeros((b, 2 * m + n), dtype=np.int64)
    scale = np.zeros(b)
    kind = np.zeros((b, n), dtype=np.int64)
    member = np.full((b, n), -1, dtype=np.int64)
    waits_on = np.full((b, n), -1, dtype=np.int64)
    for r, g in enumerate(graphs):
        gn, gm = g.n_lines, g.n_vehicles
        D[r, :gn, :gn] = g.D
        O[r, :gm, :gn] = g.O
        E[r, :gm, :gn] = g.E
        length[r, :gn] = g.length_m
        heading[r, :gn] = np.radians(g.heading_deg)
        lm[r, :gn] = True
        vm[r, :gm] = True
        veh[r, :gm] = np.stack([g.work_speed_mps, g.transfer_speed_mps, g.work_fuel_lps, g.transfer_fuel_lps], 1)
        plots = {p: i for i, p in enumerate(dict.fromkeys(g.line_plot))}
        cluster[r, m : 2 * m] = 1
        cluster[r, 2 * m : 2 * m + gn] = [2 + plots[p] for p in g.line_plot]
        cluster[r, 2 * m + gn :] = -1  # padding: no cluster
        cluster[r, gm:m] = -1
        cluster[r, m + gm : 2 * m] = -1
        scale[r] = _scale(g)
        kind[r, :gn] = g.is_headland
        prec = Precedence.of(g)
        member[r, :gn], waits_on[r, :gn] = prec.member, prec.waits_on
    res = _resources(graphs, b, n, m, D, O, E)
    res.update(_times(graphs, b, n, m, res))
    fl = np.full((b, m), -1, dtype=np.int64)
    fe = np.zeros((b, m), dtype=np.int64)
    for r, ff in enumerate(fixed_first or []):
        for k, (j, e) in (ff or {}).items():
            fl[r, int(k)], fe[r, int(k)] = int(j), int(e)
    t64 = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(torch.float64)
    s = scale
    vmax = np.where(vm[..., None], veh, 0).max(1, keepdims=True)
    vmax = np.where(vmax > 0, vmax, 1.0)
    feat = np.stack([np.cos(heading), np.sin(heading), length / s[:, None]], -1) * lm[..., None]
    return InstanceBatch(
        line_feat=torch.tensor(feat, dtype=torch.float32),
        D=torch.tensor(D / s[:, None, None, None, None], dtype=torch.float32),
        O=torch.tensor(O / s[:, None, None, None], dtype=torch.float32),
        E=torch.tensor(E / s[:, None, None, None], dtype=torch.float32),
        veh_feat=torch.tensor(veh / vmax, dtype=torch.float32),
        line_mask=torch.from_numpy(lm),
        veh_mask=torch.from_numpy(vm),
        cluster=torch.from_numpy(cluster),
        scale_m=t64(scale),
        D_m=t64(D),
        O_m=t64(O),
        E_m=t64(E),
        length_m=t64(length),
        work_speed_mps=t64(veh[..., 0]),
        transfer_speed_mps=t64(veh[..., 1]),
        work_fuel_lps=t64(veh[..., 2]),
        transfer_fuel_lps=t64(veh[..., 3]),
        flipped=torch.zeros((b, n), dtype=torch.bool),
        fixed_line=torch.from_numpy(fl),
        fixed_entrance=torch.from_numpy(fe),
        task_kind=torch.from_numpy(kind),
        member=torch.from_numpy(member),
        waits_on=torch.from_numpy(waits_on),
        **{k: t64(v) for k, v in res.items() if k not in ("collect", "profile")},
        collect=torch.from_numpy(res["collect"]),
        profile=torch.from_numpy(res["profile"]),
    )


def _times(graphs: Sequence[TaskGraph], b: int, n: int, m: int, res: dict) -> dict:
    """The travel-time tables of the batch (InstanceBatch.D_s ...): empty (P = 0) unless some
    graph has its own; then every row's (TaskGraph.travel; derived at the transfer speeds for a
    graph without), the legs through a service point through the point its metres chose."""
    p = 0 if all(g.times is None for g in graphs) else max(g.travel.n_profiles for g in graphs)
    out = {
        "profile": np.zeros((b, m), dtype=np.int64),
        "D_s": np.zeros((b, p, n, n, 2, 2)),
        "via_s": np.zeros((b, p, n, n, 2, 2)),
        "trip_s": np.zeros((b, p, n, 2)),
        "field_mps": np.ones((b, m)),
        **{k: np.zeros((b, m, n, 2)) for k in ("O_s", "E_s", "start_via_s", "out_s", "out_via_s", "end_via_s")},
    }
    if p == 0:
        return out
    for r, g in enumerate(graphs):
        gn, gm, tt = g.n_lines, g.n_vehicles, g.travel
        gp = tt.n_profiles
        out["profile"][r, :gm] = tt.profile
        out["D_s"][r, :gp, :gn, :gn] = tt.D_s
        out["O_s"][r, :gm, :gn] = tt.O_s
        out["E_s"][r, :gm, :gn] = tt.E_s
        out["field_mps"][r, :gm] = [v.field_mps for v in g.vehicles]
        out["via_s"][r, :gp, :gn, :gn] = tt.D_s
        out["start_via_s"][r, :gm, :gn] = tt.O_s
        rg = g.resources
        rs = None if rg is None else rg.resume
        out["out_s"][r, :gm, :gn] = tt.O_s if rs is None else tt.out_s
        out["out_via_s"][r, :gm, :gn] = out["out_s"][r, :gm, :gn]
        out["end_via_s"][r, :gm, :gn] = tt.E_s
        if rg is not None and rg.has_tanks and rg.n_points:
            _via_times(out, r, g, tt, rg, rs)
    return out


def _via_times(out: dict, r: int, g: TaskGraph, tt, rg, rs) -> None:
    """Row ``r``'s legs through a service point in seconds, through the point that the metres
    (:func:`_resources`) chose."""
    gn, gm = g.n_lines, g.n_vehicles
    to, frm = rg.to_point_m, rg.from_point_m  # (N, 2, Q), (Q, N, 2)
    frm_t = frm.transpose(1, 2, 0)[None]  # (1, N, 2, Q)

    def through(metres, seconds):
        q = np.argmin(metres, axis=-1)[..., None]
        return np.take_along_axis(seconds, q, axis=-1)[..., 0]

    here = rg.start_to_point_m
    here_s = tt.start_to_point_s
    if rs is not None:
        fin = np.isfinite(rs.here_to_point_m)
        here, here_s = np.where(fin, rs.here_to_point_m, here), np.where(fin, tt.here_to_point_s, here_s)
    for p in range(tt.n_profiles):
        to_s, frm_s_t = tt.to_point_s[p], tt.from_point_s[p].transpose(1, 2, 0)[None]
        out["via_s"][r, p, :gn, :gn] = through(
            to[:, None, :, None, :] + frm_t[:, :, None], to_s[:, None, :, None, :] + frm_s_t[:, :, None]
        )
        out["trip_s"][r, p, :gn] = through(to + frm.transpose(1, 2, 0), to_s + tt.from_point_s[p].transpose(1, 2, 0))
    for k in range(gm):
        p = int(tt.profile[k])
        frm_s_t = tt.from_point_s[p].transpose(1, 2, 0)
        out["out_via_s"][r, k, :gn] = through(
            rg.start_to_point_m[k][None, None, :] + frm_t[0], tt.start_to_point_s[k][None, None, :] + frm_s_t
        )
        out["start_via_s"][r, k, :gn] = through(here[k][None, None, :] + frm_t[0], here_s[k][None, None, :] + frm_s_t)
        out["end_via_s"][r, k, :gn] = through(
            to + rg.point_to_end_m[k][None, None, :], tt.to_point_s[p] + tt.point_to_end_s[k][None, None, :]
        )


def _resources(graphs: Sequence[TaskGraph], b: int, n: int, m: int, D, O, E) -> dict:
    """The tanks and shifts of each graph, padded: demand, capacity, shift, service time, idle
    rates, the legs through the best service point (without service points or tanks: the
    direct legs), the state at the start (a replan's ``Resume``)."""
    out = {
        "demand": np.zeros((b, n)),
        "capacity": np.full((b, m), np.inf),
        "shift_s": np.full((b, m), np.inf),
        "service_s": np.zeros(b),
        "idle_fuel_lps": np.zeros((b, m)),
        "collect": np.zeros(b, dtype=bool),
        "via_m": D.copy(),
        "start_via_m": O.copy(),
        "out_m": O.copy(),
        "out_via_m": O.copy(),
        "end_via_m": E.copy(),
        "trip_m": np.zeros((b, n, 2)),
        "used0": np.zeros((b, m)),
        "tau0": np.zeros((b, m)),
    }
    for r, g in enumerate(graphs):
        res = g.resources
        if res is None:
            continue
        gn, gm = g.n_lines, g.n_vehicles
        out["demand"][r, :gn] = res.demand
        out["capacity"][r, :gm] = res.capacity
        out["shift_s"][r, :gm] = res.shift_s
        out["service_s"][r] = res.service_s
        out["idle_fuel_lps"][r, :gm] = res.idle_fuel_lps
        out["collect"][r] = res.material == "collect"
        rs = res.resume
        if rs is not None:
            out["out_m"][r, :gm, :gn] = rs.out_m
        if res.has_tanks and res.n_points:
            to, frm = res.to_point_m, res.from_point_m  # (N, 2, P), (P, N, 2)
            frm_t = frm.transpose(1, 2, 0)[None]  # (1, N, 2, P)
            out["via_m"][r, :gn, :gn] = (to[:, None, :, None, :] + frm_t[:, :, None]).min(-1)
            out["out_via_m"][r, :gm, :gn] = (res.start_to_point_m[:, None, None, :] + frm_t).min(-1)  # the yard
            here = res.start_to_point_m  # where the vehicle stands at the start (a replan: not the yard)
            if rs is not None:
                here = np.where(np.isfinite(rs.here_to_point_m), rs.here_to_point_m, here)
            out["start_via_m"][r, :gm, :gn] = (here[:, None, None, :] + frm_t).min(-1)
            out["end_via_m"][r, :gm, :gn] = (to[None] + res.point_to_end_m[:, None, None, :]).min(-1)
            out["trip_m"][r, :gn] = (to + frm.transpose(1, 2, 0)).min(-1)
        if rs is not None:
            out["used0"][r, :gm] = res.resume.used
            out["tau0"][r, :gm] = np.where(np.isfinite(res.shift_s), res.resume.tau_s + res.resume.serving_s, 0.0)
    return out


# ---- exact symmetries (test-time augmentation) ----


def rotate_headings(inst: InstanceBatch, angle_rad: float, reflect: bool = False) -> InstanceBatch:
    """Rotate (and optionally mirror) every heading; distances, hence objectives, are unchanged."""
    c, s = inst.line_feat[..., 0], inst.line_feat[..., 1]
    if reflect:
        s = -s
    ca, sa = math.cos(angle_rad), math.sin(angle_rad)
    nc, ns = c * ca - s * sa, c * sa + s * ca
    mask = inst.line_mask.to(nc.dtype)
    feat = torch.stack([nc * mask, ns * mask, inst.line_feat[..., 2]], -1)
    return replace(inst, line_feat=feat)


def _flip_lines(a: torch.Tensor, flip: torch.Tensor, line_dim: int, ent_dim: int) -> torch.Tensor:
    """Swap the entrance axis ``ent_dim`` where ``flip`` (B, N) is set along ``line_dim``."""
    shape = [1] * a.dim()
    shape[0], shape[line_dim] = flip.shape
    f = flip.reshape(shape)
    return torch.where(f, a.flip(ent_dim), a)


LINE_PAIR_TABLES = ("D", "D_m", "via_m")  # (B, N, N, 2, 2): both lines' entrances swap
VEHICLE_LINE_TABLES = (
    *("O", "O_m", "E", "E_m", "start_via_m", "out_m", "out_via_m", "end_via_m"),
    *("O_s", "E_s", "start_via_s", "out_s", "out_via_s", "end_via_s"),
)  # (B, M, N, 2)
LINE_TABLES = ("trip_m",)  # (B, N, 2)
PROFILE_LINE_PAIR_TABLES = ("D_s", "via_s")  # (B, P, N, N, 2, 2)
PROFILE_LINE_TABLES = ("trip_s",)  # (B, P, N, 2)


def _flip_profiles(a: torch.Tensor, flip: torch.Tensor, fn) -> torch.Tensor:
    """``fn`` (a relabelling of a per-line table) applied to every profile of (B, P, ...)."""
    if a.shape[1] == 0:
        return a
    return torch.stack([fn(a[:, p]) for p in range(a.shape[1])], 1)


def relabel_entrances(inst: InstanceBatch, flip: torch.Tensor) -> InstanceBatch:
    """Exchange the two entrances of the lines where ``flip`` (B, N bool) is set: θ → θ + π and
    the distance tables permuted accordingly. A plan maps back by flipping those entrances."""
    flip = flip & inst.line_mask
    feat = inst.line_feat.clone()
    sign = torch.where(flip, -1.0, 1.0)
    feat[..., 0] *= sign
    feat[..., 1] *= sign

    def dd(a):
        a = _flip_lines(a, flip, 1, 3)
        return _flip_lines(a, flip, 2, 4)

    def oe(a):
        return _flip_lines(a, flip, 2, 3)

    return replace(
        inst,
        line_feat=feat,
        **{name: dd(getattr(inst, name)) for name in LINE_PAIR_TABLES},
        **{name: oe(getattr(inst, name)) for name in VEHICLE_LINE_TABLES},
        **{name: _flip_lines(getattr(inst, name), flip, 1, 2) for name in LINE_TABLES},
        **{name: _flip_profiles(getattr(inst, name), flip, dd) for name in PROFILE_LINE_PAIR_TABLES},
        **{
            name: _flip_profiles(getattr(inst, name), flip, lambda a: _flip_lines(a, flip, 1, 2))
            for name in PROFILE_LINE_TABLES
        },
        flipped=inst.flipped ^ flip,
        fixed_entrance=inst.fixed_entrance
        ^ (flip.gather(1, inst.fixed_line.clamp(min=0)) & (inst.fixed_line >= 0)).long(),
    )


def augmentations(inst: InstanceBatch, count: int, generator: torch.Generator | None = None) -> InstanceBatch:
    """``count`` copies of every instance (row-major: instance i's copies are adjacent): the
    original first, then rotations/reflections and random entrance relabellings."""
    b = inst.batch_size
    parts = []
    for a in range(count):
        if a == 0:
            parts.append(inst)
            continue
        angle = 2 * math.pi * a / count
        x = rotate_headings(inst, angle, reflect=bool(a % 2))
        flip = torch.rand(inst.line_mask.shape, generator=generator) < 0.5
        parts.append(relabel_entrances(x, flip))
    out = {f.name: torch.stack([getattr(p, f.name) for p in parts], 1).flatten(0, 1) for f in fields(inst)}
    assert out["line_feat"].shape[0] == b * count
    return InstanceBatch(**out)
