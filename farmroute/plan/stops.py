"""Service stops and day breaks: where a vehicle refills or unloads and where its days end.

docs/PROBLEM.md (tanks and shifts). A vehicle leaves its start full (``apply``) or empty
(``collect``); a task uses or yields ``demand[i]`` and is worked without interruption, so it must
fit in what is left. A service stop in the gap between two tasks drives from the first task's
exit to a service point, serves for ``service_s`` (engine idling) and drives on to the next
task. A day break drives home to the vehicle's end point; the next day starts at its start point.
A task larger than a vehicle's tank is the exception: it is worked until the tank runs out (is
full, collecting), the vehicle drives back along the part it has worked to the entrance it came
in by, on to the service point nearest for the round trip and back, and goes on where it
stopped (:func:`inner_stops`); these stops inside a task follow from the level it is entered with.
Every day, from leaving the start to reaching the end, lasts at most ``shift_s``.

The clock is the vehicle's working clock: day ``d`` (0-based) begins at ``d · shift_s``, so a
plan's time is the finish of its last day in working hours (earlier days count ``shift_s`` each).
A task that waits for its plot's group (headland precedence) starts once the group has ended on
that clock; when a break comes before it and the group ends days later, the vehicle resumes on
the day the group ends.

:func:`simulate` drives a plan with its stops exactly (every leg, wait, level and day: the
evaluator's and the outputs' figures). :func:`place_stops` places the stops of each route,
optimally for the objective given the task sequence: a label-setting shortest path over the
positions of the route (the split of route-first / cluster-second VRP heuristics), the labels
being the material since the last service, the day and the time into the day; labels dominated
on (cost, material, time into the day) are dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from farmroute.plan.objective import Objective
from farmroute.plan.plan import STOP_KINDS, Plan, PlanError, Stop
from farmroute.plan.precedence import Deadlock, Precedence
from farmroute.problem.tanks import TANK_EPS, inner_cuts
from farmroute.problem.task_graph import Resources, TaskGraph

EPS = 1e-6
LABEL_CAP = 24  # labels kept per gap and day (the lowest costs); exact below it
DAY_SPREAD = 3  # makespan (or release times): labels of the 3 earliest days at a gap compete
RELEASE_ROUNDS = 12  # placements with the group end times of the last one (headland precedence)


class Infeasible(PlanError):
    """No placement of stops lets the route be driven (a task too large, a day too short)."""


@dataclass
class Segment:
    """One piece of a driven route: ``kind`` "work" (a task), "transfer" (between tasks),
    "service" (to or from a service point), "serve" (standing at it), "home"/"out" (to the end
    point before a break, from the start point after it), "wait" (standing before a task). Times
    on the clock of its ``day`` (1-based); ``level`` is the tank after the piece."""

    kind: str
    day: int
    start_s: float
    end_s: float
    distance_m: float = 0.0
    fuel_l: float = 0.0
    level: float = 0.0
    task: tuple[int, int] | None = None  # (task, entrance) of a work piece
    along: tuple[float, float] | None = None  # a piece of a task larger than the tank: metres from its entrance
    frm: str = ""  # "start" | "yard" (a replan's day start) | "task:i:side" | "point:p" | "end"
    to: str = ""
    point: int = -1


@dataclass
class Drive:
    """A vehicle's route as driven: its pieces and totals."""

    segments: list[Segment] = field(default_factory=list)
    transfer_m: float = 0.0
    transfer_s: float = 0.0  # driving between tasks, seconds
    work_m: float = 0.0
    time_s: float = 0.0  # end of the last day on the working clock
    fuel_l: float = 0.0
    wait_s: float = 0.0
    service_s: float = 0.0
    stops: int = 0
    inner_stops: int = 0  # of ``stops``: inside tasks larger than the tank
    days: int = 0
    material: float = 0.0
    violations: list[str] = field(default_factory=list)


def _res(g: TaskGraph) -> Resources:
    if g.resources is None:
        raise PlanError("the task graph has no tanks or shifts")
    return g.resources


def resume_day(day: int, release: float | None, shift: float, out_s: float, work_s: float) -> int:
    """The day a vehicle resumes after a break on day ``day`` (-1: the day it sets off): the next
    one, or the day its next task's group ends (``release``, working clock) if later, or the day
    after that when the task, started at the release, and the drive home after it would not end
    within that day (``out_s`` the drive out, ``work_s`` the task and the drive home)."""
    d = day + 1
    if release is None or not math.isfinite(shift):
        return d
    d = max(d, int(release // shift))
    if max(d * shift + out_s, release) + work_s > (d + 1) * shift + EPS:
        d += 1
    return d


@dataclass(frozen=True)
class Inner:
    """The stops inside a task larger than the vehicle's tank: it runs out (fills up) at each of
    ``cuts_m`` (metres from the entrance the task is entered at); each time the vehicle drives
    back along the worked part to that entrance, to service point ``point`` (``to_m``) and back
    (``from_m``), serves in between, and goes on from where it stopped. ``used_after``: the
    material since the last of them when the task is done."""

    cuts_m: tuple[float, ...]
    point: int
    to_m: float
    from_m: float
    used_after: float
    to_s: float = 0.0  # the same legs in seconds (the vehicle's speed profile)
    from_s: float = 0.0
    field_mps: float = 1.0  # back along the worked part: the field speed

    @property
    def distance_m(self) -> float:
        return sum(2.0 * x + self.to_m + self.from_m for x in self.cuts_m)

    @property
    def drive_s(self) -> float:
        return sum(2.0 * x / self.field_mps + self.to_s + self.from_s for x in self.cuts_m)


def inner_stops(g: TaskGraph, k: int, task, used: float) -> Inner | None:
    """The stops inside ``task`` (line, entrance) for vehicle ``k`` entering it with ``used``
    (material since its last service); None when the task fits the vehicle's tank."""
    r = g.resources
    if r is None or not r.has_tanks:
        return None
    i, e = int(task[0]), int(task[1])
    length = float(g.length_m[i])
    cuts = inner_cuts(float(r.capacity[k]), float(r.demand[i]), length, used)
    if cuts is None:
        return None
    trip = r.to_point_m[i, e, :] + r.from_point_m[:, i, e]
    p = int(np.argmin(trip))
    after = (length - cuts[-1]) * float(r.demand[i]) / length
    to_m, from_m = float(r.to_point_m[i, e, p]), float(r.from_point_m[p, i, e])
    if g.times is None:  # every leg at the transfer speed
        vf = float(g.vehicles[k].transfer_speed_mps)
        to_s, from_s = to_m / vf, from_m / vf
    else:
        rt = g.timed(k).resources
        assert rt is not None
        to_s, from_s = float(rt.to_point_m[i, e, p]), float(rt.from_point_m[p, i, e])
    return Inner(cuts, p, to_m, from_m, after, to_s, from_s, g.vehicles[k].field_mps)


def _inner_s(g: TaskGraph, k: int, task, used: float) -> float:
    """The time of the stops inside ``task`` (0 when it fits the tank)."""
    inn = inner_stops(g, k, task, used)
    if inn is None:
        return 0.0
    return inn.drive_s + len(inn.cuts_m) * _res(g).service_s


def _work_and_home_s(g: TaskGraph, k: int, task) -> float:
    """Working ``task`` (line, entrance) and driving home from its exit, for vehicle ``k`` (with
    the stops inside a task larger than the tank, entered after a refill)."""
    i, e = task
    work = g.length_m[i] / g.work_speed_mps[k] + _inner_s(g, k, task, 0.0)
    return work + g.travel.E_s[k, i, 1 - e]


def _legs_s(legs, service_s: float) -> float:
    """How long driving ``legs`` (as _timed_legs gives them) and serving at their stops takes."""
    return sum(t + (service_s if serve else 0.0) for _, _, t, _, _, serve in legs)


def _timed_legs(g: TaskGraph, k: int, route, gap: int, kind: str, point: int):
    """:func:`_gap_legs` with each leg's seconds: (kind, distance, seconds, frm, to, serve_here),
    the seconds from the same legs on vehicle ``k``'s travel-time tables (TaskGraph.timed)."""
    before, after = _gap_legs(g, k, route, gap, kind, point)
    if g.times is None:  # every leg at the transfer speed: its metres over it (as before the tables)
        vf = float(g.vehicles[k].transfer_speed_mps)
        timed = lambda legs: None if legs is None else [(a[0], a[1], a[1] / vf, *a[2:]) for a in legs]  # noqa: E731
        return timed(before), timed(after)
    tb, ta = _gap_legs(g.timed(k), k, route, gap, kind, point)

    def join(legs, secs):
        return None if legs is None else [(a[0], a[1], float(b[1]), *a[2:]) for a, b in zip(legs, secs)]

    return join(before, tb), join(after, ta)


def _clock(day: int, tau: float, shift: float, c0: float = 0.0) -> float:
    """Seconds from the graph's time origin (working clock ``c0`` there: T in a replan)."""
    return tau if not math.isfinite(shift) else day * shift + tau - c0


def _abs(release: float | None, c0: float) -> float | None:
    """A release time (from the origin) on the working clock, as :func:`resume_day` takes it."""
    return None if release is None else release + c0


def _out_m(g: TaskGraph, r: Resources, k: int, b) -> float:
    """From vehicle ``k``'s yard (where its days start) to entrance ``b[1]`` of task ``b[0]``."""
    return float(g.O[k, b[0], b[1]] if r.resume is None else r.resume.out_m[k, b[0], b[1]])


def _yard(r: Resources) -> str:
    return "start" if r.resume is None else "yard"


def _gap_legs(g: TaskGraph, k: int, route, gap: int, kind: str, point: int):
    """The legs of gap ``gap`` of vehicle ``k``'s route for a stop of ``kind`` at ``point``:
    (before the break, after it), each a list of (kind, distance, frm, to, serve_here). In a
    replan the first gap leaves from where the vehicle stands, or (a break there) from its yard
    on a later day."""
    r = _res(g)
    n = len(route)
    a = None if gap == 0 else route[gap - 1]  # the task left, exit side 1 - e
    b = None if gap == n else route[gap]
    fa = "start" if a is None else f"task:{a[0]}:{1 - a[1]}"
    tb = "end" if b is None else f"task:{b[0]}:{b[1]}"

    def direct():
        if a is None:
            return g.O[k, b[0], b[1]]
        if b is None:
            return g.E[k, a[0], 1 - a[1]]
        return g.D[a[0], b[0], 1 - a[1], b[1]]

    def to_p(p):
        if a is not None:
            return r.to_point_m[a[0], 1 - a[1], p]
        return r.start_to_point_m[k, p] if r.resume is None else r.resume.here_to_point_m[k, p]

    def from_p(p):
        return r.point_to_end_m[k, p] if b is None else r.from_point_m[p, b[0], b[1]]

    home = g.E[k, a[0], 1 - a[1]] if a is not None else 0.0
    out = _out_m(g, r, k, b) if b is not None else 0.0
    yd = _yard(r)
    pt = f"point:{point}"
    if kind == "none":
        return [("transfer", float(direct()), fa, tb, False)], None
    if kind == "service":
        return [("service", float(to_p(point)), fa, pt, True), ("service", float(from_p(point)), pt, tb, False)], None
    home_leg = [] if a is None else [("home", float(home), fa, "end", False)]  # a replan's vehicle at home
    if kind == "break":
        return home_leg, [("out", out, yd, tb, False)]
    if kind == "service_break":
        return (
            [
                ("service", float(to_p(point)), fa, pt, True),
                ("home", float(r.point_to_end_m[k, point]), pt, "end", False),
            ],
            [("out", out, yd, tb, False)],
        )
    if kind == "break_service":  # after the last task (collect): home full, unloaded the next day
        return (
            home_leg,
            [
                ("out", float(r.start_to_point_m[k, point]), yd, pt, True),
                ("service", float(from_p(point)), pt, tb, False),
            ],
        )
    raise PlanError(f"unknown stop kind {kind!r}")  # pragma: no cover - validated


def check_stops(g: TaskGraph, plan: Plan) -> None:
    """The stops fit the routes: one list per vehicle, gaps in range and increasing, known kinds,
    existing service points, breaks only with a shift, services only with tanks."""
    r = g.resources
    if plan.stops is None:
        return
    if len(plan.stops) != g.n_vehicles:
        raise PlanError(f"plan has stops for {len(plan.stops)} vehicles, not {g.n_vehicles}")
    for k, (route, stops) in enumerate(zip(plan.routes, plan.stops)):
        name = g.vehicles[k].name
        last = -1
        for s in stops:
            if s.kind not in STOP_KINDS:
                raise PlanError(f"vehicle {name}: unknown stop kind {s.kind!r}")
            first = s.before == 0 and s.kind != "service_break" and r is not None and _may_stop_first(r, k)
            if not (0 < s.before <= len(route) or first) or s.before <= last:
                raise PlanError(f"vehicle {name}: stop before position {s.before} is out of order or range")
            last = s.before
            service = s.kind != "break"
            if service and (r is None or not r.has_tanks or not 0 <= s.point < r.n_points):
                raise PlanError(f"vehicle {name}: service stop at unknown point {s.point}")
            last_unload = s.kind == "break_service" and r is not None and r.material == "collect"
            if "break" in s.kind and (
                r is None or not math.isfinite(r.shift_s[k]) or (s.before == len(route) and not last_unload)
            ):
                raise PlanError(f"vehicle {name}: a day break without a shift or after the last task")


def _may_stop_first(r: Resources, k: int) -> bool:
    """A replan's vehicle standing at its start or end point may serve before its first task or
    rest first (set off from its yard on a later day)."""
    return r.resume is not None and not bool(r.resume.moving[k])


class _Driver:
    """One vehicle driving its route with its stops; :meth:`advance` goes as far as the
    precedence lets it (``done`` the groups' end times, ``left`` their unfinished counts)."""

    def __init__(self, g: TaskGraph, k: int, route, stops):
        self.g, self.k, self.route = g, k, route
        self.by_gap = {s.before: s for s in stops}
        self.out = Drive()
        self.r = _res(g)
        rs = self.r.resume
        self.day, self.tau, self.level_used = 0, 0.0, 0.0
        self.c0 = 0.0 if rs is None else float(rs.clock0_s)
        if rs is not None:
            self.day, self.tau, self.level_used = int(rs.day[k]), float(rs.tau_s[k]), float(rs.used[k])
        self.pos = 0
        self.serving_s = 0.0 if rs is None else float(rs.serving_s[k])
        self.shift = float(self.r.shift_s[k])
        self.cap = float(self.r.capacity[k])
        self.vw = g.work_speed_mps[k]
        self.cf, self.cw = g.transfer_fuel_lps[k], g.work_fuel_lps[k]
        self.finished = False

    def level(self) -> float:
        if not self.r.has_tanks:
            return 0.0
        return self.cap - self.level_used if self.r.material == "apply" else self.level_used

    def _drive(self, kind, dist, t, frm, to, serve):
        f = self.cf * t
        seg = Segment(kind, self.day + 1, self.tau, self.tau + t, dist, f, self.level(), frm=frm, to=to)
        self.out.segments.append(seg)
        self.out.transfer_m += dist
        self.out.transfer_s += t
        self.out.fuel_l += f
        self.tau += t
        if serve:
            p = int(to.split(":")[1])
            ss = self.r.service_s
            self.level_used = 0.0
            fi = float(self.r.idle_fuel_lps[self.k]) * ss
            self.out.segments.append(
                Segment("serve", self.day + 1, self.tau, self.tau + ss, 0.0, fi, self.level(), frm=to, to=to, point=p)
            )
            self.tau += ss
            self.out.fuel_l += fi
            self.out.service_s += ss
            self.out.stops += 1

    def _end_day(self, at: str):
        if self.tau > self.shift + EPS:
            self.out.violations.append(
                f"vehicle {self.g.vehicles[self.k].name}: day {self.day + 1} lasts {self.tau / 3600:.2f} h, "
                f"longer than its shift ({self.shift / 3600:.2f} h) {at}"
            )

    def _gap(self, gap: int, release: float | None):
        s = self.by_gap.get(gap)
        before, after = _timed_legs(
            self.g, self.k, self.route, gap, "none" if s is None else s.kind, -1 if s is None else s.point
        )
        if gap == 0 and self.serving_s > 0:  # the rest of a service stop under way at the origin
            self._serve_rest()
        if gap == 0 and self.r.resume is None:  # a first task that waits days: set off on the day it can work
            out_s = _legs_s(before, self.r.service_s)
            self.day = resume_day(-1, release, self.shift, out_s, _work_and_home_s(self.g, self.k, self.route[0]))
        for leg in before:
            self._drive(*leg)
        if after is not None:
            self._end_day("before its break")
            out_s = _legs_s(after, self.r.service_s)
            self.day = resume_day(
                self.day,
                _abs(release, self.c0),
                self.shift,
                out_s,
                _work_and_home_s(self.g, self.k, self.route[gap]) if gap < len(self.route) else 0.0,
            )
            self.tau = 0.0
            for leg in after:
                self._drive(*leg)

    def _serve_rest(self):
        rs = self.r.resume
        assert rs is not None
        p, ss = int(rs.serving_point[self.k]), self.serving_s
        fi = float(self.r.idle_fuel_lps[self.k]) * ss
        at = f"point:{p}"
        self.out.segments.append(
            Segment("serve", self.day + 1, self.tau, self.tau + ss, 0.0, fi, self.level(), frm=at, to=at, point=p)
        )
        self.tau += ss
        self.out.fuel_l += fi
        self.out.service_s += ss

    def advance(self, prec: Precedence, left: np.ndarray, done: np.ndarray) -> bool:
        moved = False
        n = len(self.route)
        while self.pos < n:
            i, e = self.route[self.pos]
            grp = prec.waits_on[i]
            if grp >= 0 and left[grp] > 0:
                return moved
            release = float(done[grp]) if grp >= 0 else None
            self._gap(self.pos, release)
            self._work(i, e, release)
            if prec.member[i] >= 0:
                left[prec.member[i]] -= 1
                done[prec.member[i]] = max(done[prec.member[i]], _clock(self.day, self.tau, self.shift, self.c0))
            self.pos += 1
            moved = True
        if n and not self.finished:
            self._gap(n, None)
            self._finish()
            self.finished = True
        return moved

    def _work(self, i, e, release):
        g, r = self.g, self.r
        now = _clock(self.day, self.tau, self.shift, self.c0)
        if release is not None and release > now:
            w = release - now
            self.out.segments.append(Segment("wait", self.day + 1, self.tau, self.tau + w, level=self.level()))
            self.tau += w
            self.out.wait_s += w
        inn = inner_stops(g, self.k, (i, e), self.level_used)
        if inn is not None and math.isfinite(inn.distance_m):
            self._work_pieces(i, e, inn)
            return
        t = g.length_m[i] / self.vw
        self.level_used += float(r.demand[i])
        if r.has_tanks and self.level_used > self.cap + TANK_EPS:
            self.out.violations.append(
                f"vehicle {g.vehicles[self.k].name}: the tank runs out in task {g.line_ids[i]} "
                f"({self.level_used:,.0f} of {self.cap:,.0f} {r.unit} since the last service)"
            )
        self._worked(i, e, 0.0, float(g.length_m[i]), t, None)
        self.out.material += float(r.demand[i])

    def _worked(self, i: int, e: int, a: float, b: float, t: float, along) -> None:
        """The work segment of task ``i`` from ``a`` to ``b`` metres (``along``: a piece of it),
        ``t`` seconds; the clock, the work and the fuel counted."""
        f = self.cw * t
        seg = Segment(
            "work",
            self.day + 1,
            self.tau,
            self.tau + t,
            0.0,
            f,
            self.level(),
            task=(i, e),
            along=along,
            frm=f"task:{i}:{e}",
            to=f"task:{i}:{1 - e}",
        )
        self.out.segments.append(seg)
        self.tau += t
        self.out.work_m += b - a
        self.out.fuel_l += f

    def _work_pieces(self, i: int, e: int, inn: Inner):
        """A task larger than the tank: worked piece by piece, with the stops between them."""
        g, r = self.g, self.r
        length = float(g.length_m[i])
        per_m = float(r.demand[i]) / length
        bounds = [0.0, *inn.cuts_m, length]
        for q, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            self.level_used += (b - a) * per_m
            self._worked(i, e, a, b, (b - a) / self.vw, (a, b))
            if q == len(inn.cuts_m):
                break
            self.level_used = min(self.level_used, self.cap)  # runs out here (rounding)
            cut, pt = f"cut:{i}:{e}:{b!r}", f"point:{inn.point}"
            back_s = b / inn.field_mps  # along the worked part, at the field speed
            self._drive("service", b + inn.to_m, back_s + inn.to_s, cut, pt, True)
            self._drive("service", inn.from_m + b, inn.from_s + back_s, pt, cut, False)
            self.out.inner_stops += 1
        self.out.material += float(r.demand[i])

    def _finish(self):
        r = self.r
        self._end_day("at its end")
        if r.has_tanks and r.material == "collect" and self.level_used > TANK_EPS:
            self.out.violations.append(
                f"vehicle {self.g.vehicles[self.k].name}: ends with {self.level_used:,.0f} {r.unit} "
                "in its tank (a collecting route unloads before its end)"
            )
        self.out.days = self.day + 1
        self.out.time_s = _clock(self.day, self.tau, self.shift, self.c0)


def simulate(g: TaskGraph, plan: Plan) -> list[Drive]:
    """Every vehicle's route driven with its stops, waits for the headland precedence included
    (:class:`Deadlock` when routes wait on each other in a circle). Violations (an empty tank,
    an overlong day) are listed in each :class:`Drive`, not raised."""
    return _drive(g, plan)[0]


def _drive(g: TaskGraph, plan: Plan) -> tuple[list[Drive], np.ndarray]:
    """The drives and when each precedence group ends (working clock)."""
    if g.resources is None:
        raise PlanError("the task graph has no tanks or shifts")
    if plan.stops is None:
        raise PlanError("the plan's service stops and day breaks are not placed (place_stops)")
    check_stops(g, plan)
    prec = Precedence.of(g)
    drivers = [_Driver(g, k, r, s) for k, (r, s) in enumerate(zip(plan.routes, plan.stops))]
    left = np.bincount(prec.member[prec.member >= 0], minlength=prec.n_groups)
    done = np.full(max(prec.n_groups, 1), -np.inf)
    moved = True
    while moved:
        moved = False
        for d in drivers:
            moved |= d.advance(prec, left, done)
    stuck = [g.vehicles[d.k].name for d in drivers if d.pos < len(d.route)]
    if stuck:
        raise Deadlock(f"vehicles {', '.join(stuck)} wait for each other's lines before their headland rounds")
    return [d.out for d in drivers], done


# ---------------------------------------------------------------------------------------------
# placing the stops: the split as a shortest path with resource labels


@dataclass
class _Label:
    used: float
    day: int
    tau: float
    dist: float
    fuel: float
    parent: _Label | None
    stop: Stop | None
    cost: float = 0.0


def _options(g: TaskGraph, k: int, gap: int, n: int, material: str | None) -> list[tuple[str, int]]:
    r = _res(g)
    tanks, shifts = r.has_tanks, math.isfinite(r.shift_s[k])
    pts = range(r.n_points) if tanks else range(0)
    if gap == 0:  # a replan's vehicle standing at its start or end point: serve first, or rest first
        if not _may_stop_first(r, k):
            return [("none", -1)]
        out = [("none", -1)] + [("service", p) for p in pts]
        return out + ([("break", -1)] + [("break_service", p) for p in pts] if shifts else [])
    if gap == n:  # a collecting vehicle unloads before its end: that day, or the next morning
        if material != "collect":
            return [("none", -1)]
        return [("none", -1)] + [("service", p) for p in pts] + ([("break_service", p) for p in pts] if shifts else [])
    out = [("none", -1)] + [("service", p) for p in pts]
    if shifts:
        out.append(("break", -1))
        out += [("service_break", p) for p in pts] + [("break_service", p) for p in pts]
    return out


class _Split:
    """The split of one vehicle's route for one objective (``release``: each task's earliest
    start on the working clock, -inf none)."""

    def __init__(
        self, g: TaskGraph, k: int, route, objective: str, release: np.ndarray | None, labels: int = LABEL_CAP
    ):
        self.g, self.k, self.route = g, k, route
        self.cap_labels = labels
        self.day_spread = DAY_SPREAD if labels <= LABEL_CAP else 10**9
        self.r = _res(g)
        self.obj = Objective.of(objective)
        self.release = release
        self.shift = float(self.r.shift_s[k])
        self.cap = float(self.r.capacity[k]) if self.r.has_tanks else math.inf
        self.vw = g.work_speed_mps[k]
        self.cf, self.cw = g.transfer_fuel_lps[k], g.work_fuel_lps[k]
        self.idle = float(self.r.idle_fuel_lps[k]) * self.r.service_s
        self.c0 = 0.0 if self.r.resume is None else float(self.r.resume.clock0_s)
        self.legs: dict = {}  # (gap, kind, point) -> legs
        self._wh: dict = {}  # task -> working it and driving home (s)
        big = [self.r.has_tanks and float(self.r.demand[i]) > self.cap + TANK_EPS for i, _ in route]
        last = max((q for q, b in enumerate(big) if b), default=-1)
        self.big_from = [q <= last for q in range(len(route) + 2)]  # a task larger than the tank at q or later

    def value(self, lab: _Label) -> float:
        if self.obj is Objective.DISTANCE:
            return lab.dist
        if self.obj is Objective.FUEL:
            return lab.fuel
        return _clock(lab.day, lab.tau, self.shift, self.c0)

    def _key(self, lab: _Label):
        # equal costs (to 1e-6: a break and a stop at a depot that is also the yard cost alike):
        # the shorter, then the earlier finish
        return (round(lab.cost, 6), round(lab.dist, 3), _clock(lab.day, lab.tau, self.shift, self.c0), lab.fuel)

    def _through(self, lab: _Label, gap: int, kind: str, point: int) -> _Label | None:
        """The label after gap ``gap`` (and its task, if any) with a stop of ``kind``."""
        before, after = self._legs(gap, kind, point)
        ss = self.r.service_s
        used, day, tau, dist, fuel = lab.used, lab.day, lab.tau, lab.dist, lab.fuel
        n = len(self.route)
        task = self.route[gap] if gap < n else None
        rel = None
        if task is not None and self.release is not None and np.isfinite(self.release[task[0]]):
            rel = float(self.release[task[0]])
        if gap == 0 and task is not None and self.r.resume is None:  # a first task that waits: set off on its day
            out_s = _legs_s(before, ss)
            day = resume_day(-1, rel, self.shift, out_s, self._work_home(task))
        for part, legs in enumerate((before, after)):
            if legs is None:
                continue
            if part == 1:
                if tau > self.shift + EPS:
                    return None
                out_s = _legs_s(legs, ss)
                work_s = 0.0 if task is None else self._work_home(task)
                day = resume_day(day, _abs(rel, self.c0), self.shift, out_s, work_s)
                tau = 0.0
            for _, d, t, _, _, serve in legs:
                tau += t + (ss if serve else 0.0)
                dist += d
                fuel += self.cf * t + (self.idle if serve else 0.0)
                used = 0.0 if serve else used
        if task is None:
            if tau > self.shift + EPS or (self.r.material == "collect" and used > TANK_EPS):
                return None
        else:
            i = task[0]
            now = _clock(day, tau, self.shift, self.c0)
            if rel is not None and rel > now:
                tau += rel - now
            inn = inner_stops(self.g, self.k, task, used)
            if inn is None:
                used += float(self.r.demand[i])
                if used > self.cap + TANK_EPS:
                    return None
            else:  # a task larger than the tank: its own stops, given the level it is entered with
                dm, n_in = inn.distance_m, len(inn.cuts_m)
                if not math.isfinite(dm):  # no service point reachable from its entrance
                    return None
                tau += inn.drive_s + n_in * ss
                dist += dm
                fuel += self.cf * inn.drive_s + n_in * self.idle
                used = inn.used_after
            t = self.g.length_m[i] / self.vw
            tau += t
            fuel += self.cw * t
            if tau > self.shift + EPS:
                return None
        stop = None if kind == "none" else Stop(gap, kind, point)
        out = _Label(used, day, tau, dist, fuel, lab, stop)
        out.cost = self.value(out)
        return out

    def _work_home(self, task) -> float:
        w = self._wh.get(task)
        if w is None:
            w = self._wh[task] = float(_work_and_home_s(self.g, self.k, task))
        return w

    def _legs(self, gap: int, kind: str, point: int):
        key = (gap, kind, point)
        if key not in self.legs:
            self.legs[key] = _timed_legs(self.g, self.k, self.route, gap, kind, point)
        return self.legs[key]

    def _prune(self, labels: list[_Label], gap: int) -> list[_Label]:
        # distance and fuel without release times: the rest of the route does not depend on
        # the day, so labels of all days compete; else per day, the DAY_SPREAD earliest days
        by_day: dict[int, list[_Label]] = {}
        across = self.obj is not Objective.TIME and self.release is None
        for lab in labels:
            by_day.setdefault(0 if across else lab.day, []).append(lab)
        if not across and len(by_day) > self.day_spread:
            by_day = {d: by_day[d] for d in sorted(by_day)[: self.day_spread]}
        use_tau = math.isfinite(self.shift) and self.obj is not Objective.TIME
        # before a task larger than the tank, more material used is not worse (it runs out sooner
        # there, nearer its entrance): labels then dominate only at the same level
        same_level = self.big_from[gap + 1]
        out = []
        for labs in by_day.values():
            labs.sort(key=self._key)  # by cost: a kept label costs no more than a later one
            kept: list[_Label] = []
            ku: list[float] = []
            kt: list[float] = []
            for lab in labs:
                u, t = lab.used + 1e-9, (lab.tau + 1e-9 if use_tau else 0.0)
                if any((abs(a - lab.used) <= 1e-9 if same_level else a <= u) and b <= t for a, b in zip(ku, kt)):
                    continue
                kept.append(lab)
                ku.append(lab.used)
                kt.append(lab.tau if use_tau else 0.0)
                if len(kept) >= self.cap_labels:
                    break
            out += kept
        return out

    def run(self) -> tuple[tuple[Stop, ...], float]:
        n = len(self.route)
        if n == 0:
            return (), 0.0
        rs = self.r.resume
        k = self.k
        labels = [_Label(0.0, 0, 0.0, 0.0, 0.0, None, None)]
        if rs is not None:
            ss, idle = float(rs.serving_s[k]), float(self.r.idle_fuel_lps[k])
            labels = [_Label(float(rs.used[k]), int(rs.day[k]), float(rs.tau_s[k]) + ss, 0.0, idle * ss, None, None)]
        material = self.r.material
        for gap in range(n + 1):
            nxt = []
            for lab in labels:
                for kind, point in _options(self.g, self.k, gap, n, material):
                    q = self._through(lab, gap, kind, point)
                    if q is not None:
                        nxt.append(q)
            labels = self._prune(nxt, gap)
            if not labels:
                raise Infeasible(self._why(gap))
        best = min(labels, key=self._key)
        stops = []
        at: _Label | None = best
        while at is not None:
            if at.stop is not None:
                stops.append(at.stop)
            at = at.parent
        return tuple(reversed(stops)), best.cost

    def _why(self, gap: int) -> str:
        name = self.g.vehicles[self.k].name
        if gap < len(self.route):
            task = self.g.line_ids[self.route[gap][0]]
            return f"vehicle {name} cannot work task {task}: it fits neither its tank nor its day with any stops"
        return f"vehicle {name} cannot get back to its end point within its shift"


def split_route(
    g: TaskGraph, k: int, route, objective: str, release: np.ndarray | None = None, labels: int = LABEL_CAP
):
    """The stops of vehicle ``k``'s ``route`` best for ``objective`` and the route's value
    (metres, seconds on the working clock or litres); :class:`Infeasible` if none can be driven.
    ``labels``: kept per gap and day (fewer: faster, possibly not the best). A route the split
    finds no stops for is split again keeping 8 × the labels of every day (pruning may have
    dropped the only labels that get through a long wait)."""
    try:
        return _Split(g, k, tuple(route), objective, release, labels).run()
    except Infeasible:
        if labels > LABEL_CAP:
            raise
        return _Split(g, k, tuple(route), objective, release, 8 * LABEL_CAP).run()


def place_stops(g: TaskGraph, plan: Plan, objective: str) -> Plan:
    """The plan with the stops of every route placed best for ``objective`` (the routes kept).

    With the headland precedence, a route's waiting tasks start when their group ends on other
    routes; the split then places each route with the group end times of the previous
    placement as release times, until the drive agrees with them (its group end times are the
    ones assumed) and breaks no tank or day. Each round's placement is driven; the best one
    that can be driven is returned (the last one if none can: the caller reports it)."""
    if g.resources is None:
        return plan
    prec = Precedence.of(g)
    stops = [split_route(g, k, r, objective)[0] for k, r in enumerate(plan.routes)]
    placed = plan.with_stops(stops)
    if not prec.any:
        return placed
    waiting = [np.array([i for i, _ in r if prec.waits_on[i] >= 0], dtype=np.int64) for r in plan.routes]
    release = None
    best, best_val = None, math.inf
    for _ in range(RELEASE_ROUNDS):
        drives, ends = _drive(g, placed)
        if not any(d.violations for d in drives):
            val = _plan_value(drives, objective)
            if val < best_val - 1e-9:
                best, best_val = placed, val
        rel = np.where(prec.waits_on >= 0, ends[np.maximum(prec.waits_on, 0)], -np.inf)
        if release is not None and np.allclose(rel, release, atol=1e-6):
            break  # the drive agrees with the release times the split assumed
        for k, r in enumerate(plan.routes):  # the routes whose waiting tasks' releases moved
            w = waiting[k]
            if len(w) and (release is None or not np.allclose(rel[w], release[w], atol=1e-6)):
                stops[k] = split_route(g, k, r, objective, rel)[0]
        release = rel
        placed = plan.with_stops(stops)
    return best if best is not None else placed


def _plan_value(drives: list[Drive], objective: str) -> float:
    obj = Objective.of(objective)
    if obj is Objective.DISTANCE:
        return sum(d.transfer_m for d in drives)
    if obj is Objective.FUEL:
        return sum(d.fuel_l for d in drives)
    return max((d.time_s for d in drives), default=0.0)


ASSIGN_LABELS = 2  # labels per gap and day in the splits that score a route on each vehicle


def assign_routes(
    g: TaskGraph, plan: Plan, objective: str, keep: frozenset[int] = frozenset(), labels: int = ASSIGN_LABELS
) -> Plan:
    """The plan's routes given to the vehicles that suit them best, with their stops placed
    (another vehicle's tank, shift, speeds or start may serve a route better): each route is
    split on each vehicle and the routes assigned to distinct vehicles — a linear assignment
    (exact for the given routes) for distance and fuel, the bottleneck assignment for time.
    Vehicles in ``keep`` (a replan's forced first tasks) keep their routes. The better of this
    and the plan, both with their stops placed and driven, is returned. ``labels``: kept per gap
    and day in the splits that score the routes (few: fast, and the ranking of the vehicles
    rarely changes; :data:`LABEL_CAP`: exact without headland waits)."""
    from scipy.optimize import linear_sum_assignment

    if g.resources is None:
        return plan
    m = g.n_vehicles
    free = [k for k in range(m) if k not in keep]
    rows = [k for k in free if plan.routes[k]]
    if not rows or len(free) < 2:
        return place_stops(g, plan, objective) if plan.stops is None else plan
    value = np.full((len(rows), len(free)), np.inf)
    for a, r in enumerate(rows):
        for b, k in enumerate(free):
            try:
                value[a, b] = split_route(g, k, plan.routes[r], objective, labels=labels)[1]
            except Infeasible:
                pass
    cols = _assignment(value, Objective.of(objective) is Objective.TIME, linear_sum_assignment)
    routes = [list(r) for r in plan.routes]
    for k in free:
        routes[k] = []
    for a, b in zip(range(len(rows)), cols):
        routes[free[b]] = list(plan.routes[rows[a]])
    candidates = [plan if plan.stops is not None else place_stops(g, plan, objective)]
    if routes != [list(r) for r in plan.routes]:
        try:
            candidates.append(place_stops(g, Plan.from_lists(routes), objective))
        except Infeasible:
            pass
    best, best_val = candidates[0], math.inf
    for p in candidates:
        drives = simulate(g, p)
        if any(d.violations for d in drives):
            continue
        v = _plan_value(drives, objective)
        if v < best_val - 1e-9:
            best, best_val = p, v
    return best


def _assignment(value: np.ndarray, bottleneck: bool, lsa) -> list[int]:
    """The column of each row: the cheapest assignment (sum), or for ``bottleneck`` the one
    whose largest value is smallest (ties: the cheapest sum among them)."""
    big = 1e18
    finite = np.where(np.isfinite(value), value, big)
    if not bottleneck:
        return list(lsa(finite)[1])
    levels = np.unique(finite)
    lo, hi = 0, len(levels) - 1
    while lo < hi:  # the smallest level at which every row still gets a column
        mid = (lo + hi) // 2
        r, c = lsa((finite > levels[mid]).astype(float))
        if (finite[r, c] > levels[mid]).any():
            lo = mid + 1
        else:
            hi = mid
    capped = np.where(finite <= levels[lo], finite, big)
    return list(lsa(capped)[1])
