"""The task graph: the immutable EDVRP instance every solver reads.

Tasks ("lines") ``0..N-1`` with two entrances each: working lines, and headland rounds
(``task_kind`` "headland": a closed pass entered and left at one point, its two entrances
meaning its two directions, its path in ``work_path_lonlat``); vehicles ``0..M-1``; and the
distance tables (metres, shortest drivable distance, turns included):

- ``D[i, j, a, b]``: from entrance ``a`` of line ``i`` to entrance ``b`` of line ``j``;
- ``O[k, i, e]``: from vehicle ``k``'s start to entrance ``e`` of line ``i``;
- ``E[k, i, e]``: from entrance ``e`` of line ``i`` to vehicle ``k``'s end.

A vehicle entering line ``i`` at entrance ``e`` works it and leaves at ``1 - e``.

``turn_kind[i, j, a, b]`` says how the leg ``D[i, j, a, b]`` is driven: 0 along the network,
else the turn shape of :data:`farmroute.geometry.turns.KINDS` (Π, bulb, three-point) whose
length ``D`` holds and which the routes draw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from farmroute.geometry.turns import KINDS, turn_xy

SCHEMA = "farmroute.task_graph/1"
INLINE_TABLES_MAX_LINES = 400  # beyond, the tables go to TABLES_FILE beside task_graph.json
TABLES_FILE = "task_graph.npz"


@dataclass(frozen=True)
class Vehicle:
    name: str
    work_speed_mps: float
    transfer_speed_mps: float
    work_fuel_lps: float
    transfer_fuel_lps: float
    start_lonlat: tuple[float, float]
    end_lonlat: tuple[float, float]
    field_speed_mps: float | None = None  # inside plots; None: the transfer speed (a graph without speeds)

    @property
    def field_mps(self) -> float:
        return self.transfer_speed_mps if self.field_speed_mps is None else self.field_speed_mps


def _frozen(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Resume:
    """Where each vehicle stands at the task graph's time origin when that is not the start of
    the operation (a replan at T, docs/PROBLEM.md "Dynamic replanning"): ``used[k]`` the
    material used (``apply``) or held (``collect``) since its last service, ``day[k]`` its
    working day (0-based), ``tau_s[k]`` the time into that day when it can set off (without a
    shift: seconds from the origin), ``moving[k]`` whether it is under way (its first task is
    forced and worked at once; a vehicle standing at its start or end point may set off on a
    later day). ``serving_s[k]`` is what is left of a service stop under way at the origin, at
    service point ``serving_point[k]`` (-1: none; the tank is counted as served and the vehicle
    stands there, idling, before it goes on). ``clock0_s`` is the working-clock time of the
    origin (T), so that the plan's times are durations from it. Days start at the vehicle's yard (its start point):
    ``out_m[k, i, e]`` from there to entrance ``e`` of task ``i``, ``yard_lonlat[k]`` where it is;
    ``here_to_point_m[k, p]`` from where the vehicle stands to service point ``p``."""

    used: np.ndarray  # (M,)
    day: np.ndarray  # (M,) int
    tau_s: np.ndarray  # (M,)
    moving: np.ndarray  # (M,) bool
    clock0_s: float
    out_m: np.ndarray  # (M, N, 2)
    yard_lonlat: np.ndarray  # (M, 2)
    serving_s: np.ndarray  # (M,)
    serving_point: np.ndarray  # (M,) int
    here_to_point_m: np.ndarray  # (M, P)

    def __post_init__(self):
        for name in ("out_m", "here_to_point_m"):
            object.__setattr__(self, name, _frozen(np.round(np.asarray(getattr(self, name), dtype=float), 3)))
        for name, dtype in (
            ("used", float),
            ("tau_s", float),
            ("yard_lonlat", float),
            ("day", np.int64),
            ("serving_s", float),
            ("serving_point", np.int64),
        ):
            object.__setattr__(self, name, _frozen(getattr(self, name), dtype))
        object.__setattr__(self, "moving", _frozen(self.moving, bool))

    def subset(self, li: np.ndarray, vi: np.ndarray) -> Resume:
        return Resume(
            self.used[vi],
            self.day[vi],
            self.tau_s[vi],
            self.moving[vi],
            self.clock0_s,
            self.out_m[np.ix_(vi, li)],
            self.yard_lonlat[vi],
            self.serving_s[vi],
            self.serving_point[vi],
            self.here_to_point_m[vi],
        )

    def to_json_dict(self) -> dict:
        r = lambda a, d=3: np.round(np.asarray(a, dtype=float), d).tolist()  # noqa: E731
        return {
            "used": r(self.used),
            "day": [int(d) for d in self.day],
            "tau_s": r(self.tau_s),
            "moving": [bool(x) for x in self.moving],
            "clock0_s": round(float(self.clock0_s), 3),
            "out_m": r(self.out_m),
            "yard_lonlat": r(self.yard_lonlat, 7),
            "serving_s": r(self.serving_s),
            "serving_point": [int(q) for q in self.serving_point],
            "here_to_point_m": [
                [None if not np.isfinite(x) else round(float(x), 3) for x in row] for row in self.here_to_point_m
            ],
        }

    @classmethod
    def from_json_dict(cls, doc: dict, n: int, m: int) -> Resume:
        return cls(
            np.asarray(doc["used"], dtype=float),
            np.asarray(doc["day"], dtype=np.int64),
            np.asarray(doc["tau_s"], dtype=float),
            np.asarray(doc["moving"], dtype=bool),
            float(doc["clock0_s"]),
            np.asarray(doc["out_m"], dtype=float).reshape(m, n, 2),
            np.asarray(doc["yard_lonlat"], dtype=float).reshape(m, 2),
            np.asarray(doc["serving_s"], dtype=float),
            np.asarray(doc["serving_point"], dtype=np.int64),
            np.array(
                [[np.inf if x is None else x for x in row] for row in doc["here_to_point_m"]], dtype=float
            ).reshape(m, -1),
        )


@dataclass(frozen=True, eq=False)
class Resources:
    """Tanks and working days (docs/PROBLEM.md, tanks and shifts).

    ``material``: "apply" (a vehicle leaves full and runs empty) or "collect" (leaves empty and
    fills), None: no tanks (shifts only). ``demand[i]``: material task ``i`` uses or yields
    (rate × working width × length, in ``unit``); ``capacity[k]`` vehicle ``k``'s tank (inf: no
    limit); ``shift_s[k]`` its longest working day (inf: none); a service stop takes
    ``service_s`` with the engine idling at ``idle_fuel_lps[k]``. Service points ``0..P-1``
    (``points_lonlat``) with distances along the network: ``to_point_m[i, e, p]`` from entrance
    ``e`` of task ``i`` to point ``p``, ``from_point_m[p, i, e]`` from ``p`` to entrance ``e``,
    ``start_to_point_m[k, p]`` and ``point_to_end_m[k, p]`` for vehicle ``k``'s start (its yard
    in a replan: ``resume``) and end."""

    material: str | None
    unit: str
    rate_per_m2: float
    demand: np.ndarray  # (N,)
    capacity: np.ndarray  # (M,)
    shift_s: np.ndarray  # (M,)
    service_s: float
    idle_fuel_lps: np.ndarray  # (M,)
    points_lonlat: np.ndarray  # (P, 2)
    to_point_m: np.ndarray  # (N, 2, P)
    from_point_m: np.ndarray  # (P, N, 2)
    start_to_point_m: np.ndarray  # (M, P)
    point_to_end_m: np.ndarray  # (M, P)
    resume: Resume | None = None  # a replan: each vehicle's tank, day and time at the origin

    def __post_init__(self):
        for name in ("demand", "to_point_m", "from_point_m", "start_to_point_m", "point_to_end_m"):
            object.__setattr__(self, name, _frozen(np.round(np.asarray(getattr(self, name), dtype=float), 3)))
        for name in ("capacity", "shift_s", "idle_fuel_lps", "points_lonlat"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def has_tanks(self) -> bool:
        return self.material is not None

    @property
    def has_shifts(self) -> bool:
        return bool(np.isfinite(self.shift_s).any())

    @property
    def n_points(self) -> int:
        return len(self.points_lonlat)

    def day_start_s(self, k: int, day: int) -> float:
        """Where vehicle ``k``'s ``day`` (1-based) begins on its working clock (0 without a shift)."""
        shift = float(self.shift_s[k])
        return 0.0 if not np.isfinite(shift) else (day - 1) * shift

    def origin_s(self, k: int, day: int) -> float:
        """Where vehicle ``k``'s ``day`` (1-based) begins, in seconds from the graph's time
        origin (the plan's clock: equal to :meth:`day_start_s` but in a replan)."""
        if self.resume is None or not np.isfinite(float(self.shift_s[k])):
            return self.day_start_s(k, day)
        return self.day_start_s(k, day) - self.resume.clock0_s

    def subset(self, li: np.ndarray, vi: np.ndarray) -> Resources:
        return Resources(
            self.material,
            self.unit,
            self.rate_per_m2,
            self.demand[li],
            self.capacity[vi],
            self.shift_s[vi],
            self.service_s,
            self.idle_fuel_lps[vi],
            self.points_lonlat,
            self.to_point_m[li],
            self.from_point_m[:, li],
            self.start_to_point_m[vi],
            self.point_to_end_m[vi],
            None if self.resume is None else self.resume.subset(li, vi),
        )

    def to_json_dict(self) -> dict:
        r = lambda a, d=3: np.round(np.asarray(a, dtype=float), d).tolist()  # noqa: E731
        inf = lambda a: [None if not np.isfinite(x) else float(x) for x in a]  # noqa: E731
        return {
            "material": self.material,
            "unit": self.unit,
            "rate_per_m2": self.rate_per_m2,
            "demand": r(self.demand),
            "capacity": inf(self.capacity),
            "shift_s": inf(self.shift_s),
            "service_s": self.service_s,
            "idle_fuel_lps": r(self.idle_fuel_lps, 9),
            "points_lonlat": r(self.points_lonlat, 7),
            "to_point_m": r(self.to_point_m),
            "from_point_m": r(self.from_point_m),
            "start_to_point_m": r(self.start_to_point_m),
            "point_to_end_m": r(self.point_to_end_m),
            **({} if self.resume is None else {"resume": self.resume.to_json_dict()}),
        }

    @classmethod
    def from_json_dict(cls, doc: dict, n: int, m: int) -> Resources:
        inf = lambda a: np.array([np.inf if x is None else x for x in a], dtype=float)  # noqa: E731
        p = len(doc["points_lonlat"])
        return cls(
            doc["material"],
            doc["unit"],
            float(doc["rate_per_m2"]),
            np.asarray(doc["demand"], dtype=float),
            inf(doc["capacity"]),
            inf(doc["shift_s"]),
            float(doc["service_s"]),
            np.asarray(doc["idle_fuel_lps"], dtype=float),
            np.asarray(doc["points_lonlat"], dtype=float).reshape(p, 2),
            np.asarray(doc["to_point_m"], dtype=float).reshape(n, 2, p),
            np.asarray(doc["from_point_m"], dtype=float).reshape(p, n, 2),
            np.asarray(doc["start_to_point_m"], dtype=float).reshape(m, p),
            np.asarray(doc["point_to_end_m"], dtype=float).reshape(m, p),
            None if doc.get("resume") is None else Resume.from_json_dict(doc["resume"], n, m),
        )


@dataclass(frozen=True, eq=False)
class TravelTimes:
    """Seconds along the same shortest paths as D/O/E (docs/PROBLEM.md "Speeds"): each edge at
    its speed for the vehicle's speed profile (roads capped per class and by maxspeed, the
    field speed inside plots, the transfer speed elsewhere; a turn between lines at the field
    speed). ``profile[k]``: vehicle ``k``'s profile; ``D_s[p]`` like D for profile ``p``;
    ``O_s``/``E_s`` like O/E, each vehicle at its own profile. With tanks the service-point
    tables: ``to_point_s[p]`` like Resources.to_point_m, ``from_point_s[p]``,
    ``start_to_point_s``/``point_to_end_s`` per vehicle; in a replan ``out_s``/``here_to_point_s``
    like Resume's (None without them)."""

    profile: np.ndarray  # (M,) int
    D_s: np.ndarray  # (P, N, N, 2, 2)
    O_s: np.ndarray  # (M, N, 2)
    E_s: np.ndarray  # (M, N, 2)
    to_point_s: np.ndarray | None = None  # (P, N, 2, Q)
    from_point_s: np.ndarray | None = None  # (P, Q, N, 2)
    start_to_point_s: np.ndarray | None = None  # (M, Q)
    point_to_end_s: np.ndarray | None = None  # (M, Q)
    out_s: np.ndarray | None = None  # (M, N, 2)
    here_to_point_s: np.ndarray | None = None  # (M, Q)
    rounded: bool = True  # kept at the millisecond, as task_graph.json writes them (derived ones: exact)

    _TABLES = (
        "D_s",
        "O_s",
        "E_s",
        "to_point_s",
        "from_point_s",
        "start_to_point_s",
        "point_to_end_s",
        "out_s",
        "here_to_point_s",
    )

    def __post_init__(self):
        object.__setattr__(self, "profile", _frozen(self.profile, np.int64))
        for name in self._TABLES:
            a = getattr(self, name)
            if a is not None:
                a = np.asarray(a, dtype=float)
                object.__setattr__(self, name, _frozen(np.round(a, 3) if self.rounded else a))

    @property
    def n_profiles(self) -> int:
        return len(self.D_s)

    def replace(self, **changes) -> TravelTimes:
        from dataclasses import replace

        return replace(self, **changes)

    def subset(self, li: np.ndarray, vi: np.ndarray) -> TravelTimes:
        """Restricted to lines ``li`` and vehicles ``vi`` (the profiles kept as they are)."""
        opt = lambda a, f: None if a is None else f(a)  # noqa: E731
        return TravelTimes(
            self.profile[vi],
            self.D_s[:, li][:, :, li],
            self.O_s[np.ix_(vi, li)],
            self.E_s[np.ix_(vi, li)],
            opt(self.to_point_s, lambda a: a[:, li]),
            opt(self.from_point_s, lambda a: a[:, :, li]),
            opt(self.start_to_point_s, lambda a: a[vi]),
            opt(self.point_to_end_s, lambda a: a[vi]),
            opt(self.out_s, lambda a: a[np.ix_(vi, li)]),
            opt(self.here_to_point_s, lambda a: a[vi]),
            rounded=self.rounded,
        )

    def to_json_dict(self, external: bool = False) -> dict:
        """The tables inline, or with ``external`` only their shapes (the arrays are
        :meth:`arrays`', in the tables file)."""
        doc: dict = {"profile": [int(p) for p in self.profile]}
        for name in self._TABLES:
            a = getattr(self, name)
            if a is not None:
                if not external:
                    doc[name] = [
                        [None if not np.isfinite(x) else float(x) for x in row] for row in a.reshape(len(a), -1)
                    ]
                doc[name + "_shape"] = list(a.shape)
        return doc

    def arrays(self) -> dict:
        return {"times_" + n: getattr(self, n) for n in self._TABLES if getattr(self, n) is not None}

    @classmethod
    def from_json_dict(cls, doc: dict, tables: dict | None = None) -> TravelTimes:
        def table(name):
            if name + "_shape" not in doc:
                return None
            if tables is not None:
                return np.asarray(tables["times_" + name], dtype=float).reshape(doc[name + "_shape"])
            rows = [[np.inf if x is None else x for x in row] for row in doc[name]]
            return np.array(rows, dtype=float).reshape(doc[name + "_shape"])

        return cls(np.asarray(doc["profile"], dtype=np.int64), *(table(n) for n in cls._TABLES))


def derived_times(g: TaskGraph) -> TravelTimes:
    """The travel times of a graph that gives none: every metre at the vehicle's transfer speed
    (one profile per distinct speed)."""
    vf = g.transfer_speed_mps
    speeds, profile = np.unique(vf, return_inverse=True)
    r = g.resources
    rs = None if r is None else r.resume

    def per_k(a: np.ndarray) -> np.ndarray:
        return a / vf.reshape((-1,) + (1,) * (a.ndim - 1))

    def shared(a: np.ndarray) -> np.ndarray:
        return np.stack([a / v for v in speeds])

    return TravelTimes(
        profile,
        shared(g.D),
        per_k(g.O),
        per_k(g.E),
        None if r is None else shared(r.to_point_m),
        None if r is None else shared(r.from_point_m),
        None if r is None else per_k(r.start_to_point_m),
        None if r is None else per_k(r.point_to_end_m),
        None if rs is None else per_k(rs.out_m),
        None if rs is None else per_k(rs.here_to_point_m),
        rounded=False,
    )


@dataclass(frozen=True, eq=False)
class TaskGraph:
    crs: str
    line_ids: tuple[str, ...]
    line_plot: tuple[str, ...]
    length_m: np.ndarray  # (N,)
    heading_deg: np.ndarray  # (N,) true-north bearing of entrance 0 -> 1, [0, 360)
    entrances_lonlat: np.ndarray  # (N, 2, 2)
    vehicles: tuple[Vehicle, ...]
    D: np.ndarray  # (N, N, 2, 2)
    O: np.ndarray  # (M, N, 2)
    E: np.ndarray  # (M, N, 2)
    working_width_m: float
    turning_radius_m: float
    plots: tuple[dict, ...] = ()
    turn_kind: np.ndarray | None = None  # (N, N, 2, 2) int8, None: every leg along the network
    task_kind: tuple[str, ...] = ()  # per task "line" | "headland" (a round); () = every task a line
    work_path_lonlat: tuple = ()  # per task its worked path (k, 2) lon/lat when not straight (rounds)
    headland: str = "skip"  # when rounds are worked: last | first | any (after/before/with the lines)
    resources: Resources | None = None  # tanks and working days; None: neither
    times: TravelTimes | None = None  # seconds per speed profile; None: every metre at the transfer speed
    # in-memory only: the network paths and node ids, for drawing routes along the network
    paths: Any = field(default=None, repr=False, compare=False)
    start_node: np.ndarray | None = field(default=None, repr=False, compare=False)
    end_node: np.ndarray | None = field(default=None, repr=False, compare=False)
    service_node: np.ndarray | None = field(default=None, repr=False, compare=False)
    yard_node: np.ndarray | None = field(default=None, repr=False, compare=False)  # a replan's day starts

    def __post_init__(self):
        # distances and lengths are kept at the millimetre, exactly as task_graph.json writes
        # them, so that anyone can recompute a plan's figures from the file
        for name in ("length_m", "D", "O", "E"):
            object.__setattr__(self, name, _frozen(np.round(np.asarray(getattr(self, name), dtype=float), 3)))
        for name in ("heading_deg", "entrances_lonlat"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        n, m = len(self.line_ids), len(self.vehicles)
        if not self.task_kind:
            object.__setattr__(self, "task_kind", ("line",) * n)
        if not self.work_path_lonlat:
            object.__setattr__(self, "work_path_lonlat", (None,) * n)
        object.__setattr__(
            self, "work_path_lonlat", tuple(None if q is None else _frozen(q) for q in self.work_path_lonlat)
        )
        if len(self.task_kind) != n or len(self.work_path_lonlat) != n:
            raise ValueError(f"task graph: task_kind/work_path_lonlat do not have {n} entries")
        if self.turn_kind is not None:
            object.__setattr__(self, "turn_kind", _frozen(self.turn_kind, np.int8))
            if self.turn_kind.shape != (n, n, 2, 2):
                raise ValueError(f"task graph: turn_kind has shape {self.turn_kind.shape}, expected {(n, n, 2, 2)}")
        checks = {
            "line_plot": (len(self.line_plot), n),
            "length_m": (self.length_m.shape, (n,)),
            "D": (self.D.shape, (n, n, 2, 2)),
            "O": (self.O.shape, (m, n, 2)),
            "E": (self.E.shape, (m, n, 2)),
        }
        for name, (got, want) in checks.items():
            if got != want:
                raise ValueError(f"task graph: {name} has shape {got}, expected {want}")

    @property
    def n_lines(self) -> int:
        return len(self.line_ids)

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicles)

    @cached_property
    def is_headland(self) -> np.ndarray:
        """(N,) bool: the task is a headland round (computed once: the evaluator asks every call)."""
        out = np.array([k == "headland" for k in self.task_kind], dtype=bool)
        out.setflags(write=False)
        return out

    @property
    def has_precedence(self) -> bool:
        """Whether some task must wait for others (rounds after or before their plot's lines)."""
        return self.headland in ("last", "first") and bool(self.is_headland.any())

    @cached_property
    def base(self) -> TaskGraph:
        """The same instance without tanks and shifts: what the solvers that plan only task
        sequences see (their stops are placed afterwards, farmroute.plan.stops)."""
        if self.resources is None:
            return self
        from dataclasses import replace

        return replace(self, resources=None)

    @cached_property
    def travel(self) -> TravelTimes:
        """The travel times (seconds) of every table: the graph's own, or derived at the
        transfer speeds."""
        return self.times if self.times is not None else derived_times(self)

    @cached_property
    def _twins(self) -> dict:
        return {}

    def timed(self, k: int) -> TaskGraph:
        """The graph in seconds for vehicle ``k``: its D is ``D_s`` of ``k``'s profile, O/E and the
        service-point tables likewise (each vehicle's row at its own profile), and every vehicle's
        transfer speed 1, so that a leg's "metres" there are its seconds. Only vehicle ``k``'s
        rows (and those of vehicles with its profile) mean anything."""
        from dataclasses import replace

        tt = self.travel
        p = int(tt.profile[k])
        if p not in self._twins:
            r = self.resources
            if r is not None:
                rs = r.resume
                if rs is not None:
                    assert tt.out_s is not None and tt.here_to_point_s is not None
                    rs = replace(rs, out_m=tt.out_s, here_to_point_m=tt.here_to_point_s)
                assert tt.to_point_s is not None and tt.from_point_s is not None
                assert tt.start_to_point_s is not None and tt.point_to_end_s is not None
                r = replace(
                    r,
                    to_point_m=tt.to_point_s[p],
                    from_point_m=tt.from_point_s[p],
                    start_to_point_m=tt.start_to_point_s,
                    point_to_end_m=tt.point_to_end_s,
                    resume=rs,
                )
            vehicles = tuple(replace(v, transfer_speed_mps=1.0, field_speed_mps=None) for v in self.vehicles)
            twin = replace(
                self, D=tt.D_s[p], O=tt.O_s, E=tt.E_s, vehicles=vehicles, resources=r, times=None, paths=None
            )
            for name, a in (("D", tt.D_s[p]), ("O", tt.O_s), ("E", tt.E_s)):  # the seconds as they are, not
                object.__setattr__(twin, name, _frozen(a))  # rounded again (derived ones are exact)
            self._twins[p] = twin
        return self._twins[p]

    @property
    def has_resources(self) -> bool:
        """Tanks or shifts: routes get service stops and day breaks (farmroute.plan.stops)."""
        return self.resources is not None

    @property
    def vehicle_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.vehicles)

    def _vec(self, attr: str) -> np.ndarray:
        return np.array([getattr(v, attr) for v in self.vehicles], dtype=float)

    @property
    def work_speed_mps(self) -> np.ndarray:
        return self._vec("work_speed_mps")

    @property
    def transfer_speed_mps(self) -> np.ndarray:
        return self._vec("transfer_speed_mps")

    @property
    def work_fuel_lps(self) -> np.ndarray:
        return self._vec("work_fuel_lps")

    @property
    def transfer_fuel_lps(self) -> np.ndarray:
        return self._vec("transfer_fuel_lps")

    def line_index(self, line_id: str) -> int:
        try:
            return self.line_ids.index(line_id)
        except ValueError:
            raise KeyError(f"unknown line {line_id!r}") from None

    def subset(self, lines, vehicles) -> TaskGraph:
        """The instance restricted to some lines and vehicles (index arrays, in the order given);
        without network paths."""
        li = np.asarray(lines, dtype=np.int64)
        vi = np.asarray(vehicles, dtype=np.int64)
        return TaskGraph(
            crs=self.crs,
            line_ids=tuple(self.line_ids[i] for i in li),
            line_plot=tuple(self.line_plot[i] for i in li),
            length_m=self.length_m[li],
            heading_deg=self.heading_deg[li],
            entrances_lonlat=self.entrances_lonlat[li],
            vehicles=tuple(self.vehicles[k] for k in vi),
            D=self.D[np.ix_(li, li)],
            O=self.O[np.ix_(vi, li)],
            E=self.E[np.ix_(vi, li)],
            working_width_m=self.working_width_m,
            turning_radius_m=self.turning_radius_m,
            plots=self.plots,
            turn_kind=None if self.turn_kind is None else self.turn_kind[np.ix_(li, li)],
            task_kind=tuple(self.task_kind[i] for i in li),
            work_path_lonlat=tuple(self.work_path_lonlat[i] for i in li),
            headland=self.headland,
            resources=None if self.resources is None else self.resources.subset(li, vi),
            times=None if self.times is None else self.times.subset(li, vi),
        )

    def turn_of(self, i: int, j: int, a: int, b: int) -> int:
        """The turn code of leg ``D[i, j, a, b]`` (0: along the network)."""
        return 0 if self.turn_kind is None else int(self.turn_kind[i, j, a, b])

    def turn_path(self, i: int, j: int, a: int, b: int, ends_xy: np.ndarray):
        """The drawn turn of leg ``D[i, j, a, b]`` and its kind's name, or None when the leg runs
        along the network; ``ends_xy`` (N, 2, 2): the entrances in metres (this graph's CRS)."""
        kind = self.turn_of(i, j, a, b)
        if kind == 0:
            return None
        u = ends_xy[i, a] - ends_xy[i, 1 - a]  # the heading leaving line i
        if np.linalg.norm(u) < 1e-6:  # a rest line worked to its end: the next line's, reversed
            u = ends_xy[j, b] - ends_xy[j, 1 - b]
        return turn_xy(ends_xy[i, a], u / np.linalg.norm(u), ends_xy[j, b], self.turning_radius_m, kind), KINDS[kind]

    def turn_counts(self, legs) -> dict[str, int]:
        """How many of the legs ``(i, j, a, b)`` are driven as each turn shape or along the network."""
        out = dict.fromkeys(KINDS, 0)
        for leg in legs:
            out[KINDS[self.turn_of(*leg)]] += 1
        return out

    # ---- JSON (schema farmroute.task_graph/1) ----
    @property
    def tables_external(self) -> bool:
        """True on a farm of more than INLINE_TABLES_MAX_LINES tasks: task_graph.json names its
        tables file (TABLES_FILE, numpy's .npz) instead of holding D, O, E, the turns and the
        travel times (as JSON they would take gigabytes of memory and minutes)."""
        return self.n_lines > INLINE_TABLES_MAX_LINES

    def table_arrays(self) -> dict:
        """The arrays of the tables file (:attr:`tables_external`)."""
        turns = np.zeros((self.n_lines,) * 2 + (2, 2), np.int8) if self.turn_kind is None else self.turn_kind
        return {
            "D": self.D,
            "O": self.O,
            "E": self.E,
            "turn_kind": turns,
            **(self.times.arrays() if self.times else {}),
        }

    def to_json_dict(self) -> dict:
        r = lambda a, d: np.round(np.asarray(a, dtype=float), d).tolist()  # noqa: E731
        ext = self.tables_external
        return {
            "schema": SCHEMA,
            "crs": self.crs,
            "working_width_m": self.working_width_m,
            "turning_radius_m": self.turning_radius_m,
            "plots": list(self.plots),
            "headland": self.headland,
            "lines": [
                {
                    "id": lid,
                    "plot": plot,
                    "kind": kind,
                    "length_m": round(float(length), 3),
                    "heading_deg": round(float(head), 3),
                    "entrances_lonlat": r(ent, 7),
                    **({} if path is None else {"path_lonlat": r(path, 7)}),
                }
                for lid, plot, kind, length, head, ent, path in zip(
                    self.line_ids,
                    self.line_plot,
                    self.task_kind,
                    self.length_m,
                    self.heading_deg,
                    self.entrances_lonlat,
                    self.work_path_lonlat,
                )
            ],
            "vehicles": [
                {
                    "name": v.name,
                    "work_speed_mps": v.work_speed_mps,
                    "transfer_speed_mps": v.transfer_speed_mps,
                    "work_fuel_lps": v.work_fuel_lps,
                    "transfer_fuel_lps": v.transfer_fuel_lps,
                    "start_lonlat": [round(x, 7) for x in v.start_lonlat],
                    "end_lonlat": [round(x, 7) for x in v.end_lonlat],
                    **({} if v.field_speed_mps is None else {"field_speed_mps": v.field_speed_mps}),
                }
                for v in self.vehicles
            ],
            **(
                {"tables_file": TABLES_FILE, "turns": {"kinds": list(KINDS)}}
                if ext
                else {
                    "D": r(self.D, 3),
                    "O": r(self.O, 3),
                    "E": r(self.E, 3),
                    "turns": {
                        "kinds": list(KINDS),
                        "legs": [] if self.turn_kind is None else np.argwhere(self.turn_kind > 0).tolist(),
                        "kind": [] if self.turn_kind is None else self.turn_kind[self.turn_kind > 0].tolist(),
                    },
                }
            ),
            **({} if self.resources is None else {"resources": self.resources.to_json_dict()}),
            **({} if self.times is None else {"times": self.times.to_json_dict(external=ext)}),
        }

    @classmethod
    def from_json_dict(cls, doc: dict, tables: dict | None = None) -> TaskGraph:
        """The graph of a task_graph.json document; ``tables``: the arrays of the tables file
        it names (``tables_file``), if it names one."""
        if doc.get("schema") != SCHEMA:
            raise ValueError(f"not a {SCHEMA} document (schema {doc.get('schema')!r})")
        lines, vehicles = doc["lines"], doc["vehicles"]
        n, m = len(lines), len(vehicles)
        if "tables_file" in doc and tables is None:
            raise ValueError(f"its tables are in {doc['tables_file']}, which was not read")
        if "tables_file" not in doc:
            tables = None
        src = tables if tables is not None else doc
        return cls(
            crs=doc["crs"],
            line_ids=tuple(x["id"] for x in lines),
            line_plot=tuple(x["plot"] for x in lines),
            length_m=np.asarray([x["length_m"] for x in lines], dtype=float),
            heading_deg=np.asarray([x["heading_deg"] for x in lines], dtype=float),
            entrances_lonlat=np.array([x["entrances_lonlat"] for x in lines], dtype=float).reshape(n, 2, 2),
            vehicles=tuple(
                Vehicle(
                    v["name"],
                    v["work_speed_mps"],
                    v["transfer_speed_mps"],
                    v["work_fuel_lps"],
                    v["transfer_fuel_lps"],
                    tuple(v["start_lonlat"]),
                    tuple(v["end_lonlat"]),
                    v.get("field_speed_mps"),
                )
                for v in vehicles
            ),
            D=np.asarray(src["D"], dtype=float).reshape(n, n, 2, 2),
            O=np.asarray(src["O"], dtype=float).reshape(m, n, 2),
            E=np.asarray(src["E"], dtype=float).reshape(m, n, 2),
            working_width_m=doc.get("working_width_m", 0.0),
            turning_radius_m=doc.get("turning_radius_m", 0.0),
            plots=tuple(doc.get("plots", ())),
            turn_kind=_turn_kind(doc.get("turns"), n) if tables is None else _turn_table(tables["turn_kind"], n),
            task_kind=tuple(x.get("kind", "line") for x in lines),
            work_path_lonlat=tuple(
                None if "path_lonlat" not in x else np.asarray(x["path_lonlat"], dtype=float).reshape(-1, 2)
                for x in lines
            ),
            headland=doc.get("headland", "skip"),
            resources=None if doc.get("resources") is None else Resources.from_json_dict(doc["resources"], n, m),
            times=None if doc.get("times") is None else TravelTimes.from_json_dict(doc["times"], tables),
        )


def _turn_table(a, n: int) -> np.ndarray | None:
    a = np.asarray(a, dtype=np.int8).reshape(n, n, 2, 2)
    return a if a.any() else None


def _turn_kind(doc: dict | None, n: int) -> np.ndarray | None:
    """The turn table of task_graph.json's ``turns`` (legs ``[i, j, a, b]`` and their kinds)."""
    if not doc:
        return None
    codes = {name: k for k, name in enumerate(KINDS)}
    out = np.zeros((n, n, 2, 2), np.int8)
    legs = np.asarray(doc["legs"], dtype=np.int64).reshape(-1, 4)
    kinds = [codes[doc["kinds"][int(k)]] for k in doc["kind"]]
    if len(legs):
        out[legs[:, 0], legs[:, 1], legs[:, 2], legs[:, 3]] = kinds
    return out
