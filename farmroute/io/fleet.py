"""Fleet file (YAML): the operation, the depot and the vehicles, validated with pydantic.

Farmer units at the edge (km/h, L/h); every speed and rate is converted to SI (m/s, L/s) here.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from farmroute.errors import InputError

KMH_TO_MPS = 1000.0 / 3600.0
LPH_TO_LPS = 1.0 / 3600.0

LonLat = tuple[float, float]
HEADLAND_MODES = ("last", "first", "any", "skip")
# A refill or unload stop when the fleet file gives none: filling a 3,000 L sprayer from a
# 1,000 L/min yard pump takes a few minutes, coupling and checks add as many (docs/PROBLEM.md).
DEFAULT_SERVICE_MIN = 10.0
# cross-country straight drives up to this long (a gap between neighbouring plots, a yard beside
# a field) are used silently; longer ones make the plan warn, and --no-free-travel refuses them
DEFAULT_FREE_TRAVEL_MAX_M = 300.0
# A 100-200 kW tractor idling burns about 2-4 L/h (tractor test reports); 3 L/h unless stated.
DEFAULT_IDLE_FUEL_LPH = 3.0
# Caps on the transfer speed per OpenStreetMap road class (km/h) unless the fleet file gives its
# own (operation.road_speeds_kmh): on unpaved farm tracks and service ways a tractor with a
# trailer or a sprayer keeps to about 25 km/h; on the public classes the way's maxspeed tag and
# the vehicle's own transfer speed are the limits. "farm" is a field file's road without a class.
ROAD_CLASSES = ("primary", "secondary", "tertiary", "unclassified", "residential", "service", "track", "farm")
DEFAULT_ROAD_SPEEDS_KMH = {"track": 25.0, "service": 25.0}
HA_M2 = 10_000.0


def _check_lonlat(value: LonLat) -> LonLat:
    lon, lat = value
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise ValueError(f"[{lon}, {lat}] is not a WGS84 [lon, lat] pair")
    return value


class OperationSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    working_width_m: float = Field(gt=0)
    headland_width_m: float | None = Field(default=None, gt=0)
    turning_radius_m: float = Field(default=0.0, ge=0)
    min_line_length_m: float | None = Field(default=None, ge=0)
    # the headland rounds: after a plot's lines (last), before them (first), in any order, or not
    # planned at all (skip: the inner lines only, the papers' problem)
    headland: Literal["last", "first", "any", "skip"] = "last"
    # the longest straight drive outside plots and roads (cross-country) a plan may use silently
    free_travel_max_m: float = Field(default=DEFAULT_FREE_TRAVEL_MAX_M, ge=0)
    # caps on the transfer speed per road class, km/h (over DEFAULT_ROAD_SPEEDS_KMH)
    road_speeds_kmh: dict[str, float] | None = None
    # tanks and hoppers (all optional): what the work does with material and at what rate
    material: Literal["apply", "collect"] | None = None
    rate_per_ha: float | None = Field(default=None, gt=0)
    unit: Literal["L", "kg", "t"] = "L"
    service_time_min: float = Field(default=DEFAULT_SERVICE_MIN, ge=0)
    service_points: Literal["depot"] | list[LonLat] = "depot"

    @field_validator("road_speeds_kmh")
    @classmethod
    def _road_speeds(cls, v):
        if v is None:
            return v
        for name, kmh in v.items():
            if name not in ROAD_CLASSES:
                raise ValueError(f"unknown road class {name!r}; the classes are {', '.join(ROAD_CLASSES)}")
            if not kmh > 0:
                raise ValueError(f"the speed of road class {name!r} must be > 0 km/h (got {kmh})")
        return v

    @field_validator("service_points")
    @classmethod
    def _points(cls, v):
        if v == "depot":
            return v
        if not v:
            raise ValueError("is empty; write service_points: depot or a list of [lon, lat]")
        return [_check_lonlat(p) for p in v]


class VehicleSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: str = Field(min_length=1)
    work_speed_kmh: float | None = Field(default=None, gt=0)
    work_speed_mps: float | None = Field(default=None, gt=0)
    transfer_speed_kmh: float | None = Field(default=None, gt=0)
    transfer_speed_mps: float | None = Field(default=None, gt=0)
    # driving inside a plot (headland turns, along the headland); default the working speed
    field_speed_kmh: float | None = Field(default=None, gt=0)
    field_speed_mps: float | None = Field(default=None, gt=0)
    work_fuel_lph: float | None = Field(default=None, ge=0)
    work_fuel_lps: float | None = Field(default=None, ge=0)
    transfer_fuel_lph: float | None = Field(default=None, ge=0)
    transfer_fuel_lps: float | None = Field(default=None, ge=0)
    start: Literal["depot"] | LonLat = "depot"
    end: Literal["depot"] | LonLat = "depot"
    capacity: float | None = Field(default=None, gt=0)  # tank / hopper / grain tank, in operation.unit
    shift_h: float | None = Field(default=None, gt=0, le=24)  # longest working day, start to end point
    idle_fuel_lph: float = Field(default=DEFAULT_IDLE_FUEL_LPH, ge=0)  # engine idling at a service stop

    @field_validator("start", "end")
    @classmethod
    def _lonlat(cls, v):
        return v if v == "depot" else _check_lonlat(v)

    @model_validator(mode="after")
    def _one_unit_each(self):
        for base, farmer, si in (
            ("work_speed", "kmh", "mps"),
            ("transfer_speed", "kmh", "mps"),
            ("work_fuel", "lph", "lps"),
            ("transfer_fuel", "lph", "lps"),
        ):
            a, b = getattr(self, f"{base}_{farmer}"), getattr(self, f"{base}_{si}")
            if a is None and b is None:
                raise ValueError(f"{base}_{farmer} is missing (or give {base}_{si})")
            if a is not None and b is not None:
                raise ValueError(f"give either {base}_{farmer} or {base}_{si}, not both")
        if self.field_speed_kmh is not None and self.field_speed_mps is not None:
            raise ValueError("give either field_speed_kmh or field_speed_mps, not both")
        if self.transfer_speed_mps_si < self.work_speed_mps_si:
            raise ValueError(
                f"transfer speed ({self.transfer_speed_mps_si / KMH_TO_MPS:.1f} km/h) is below the "
                f"working speed ({self.work_speed_mps_si / KMH_TO_MPS:.1f} km/h); road travel is "
                "never slower than working"
            )
        return self

    @property
    def work_speed_mps_si(self) -> float:
        return self.work_speed_mps if self.work_speed_mps is not None else self.work_speed_kmh * KMH_TO_MPS

    @property
    def transfer_speed_mps_si(self) -> float:
        return self.transfer_speed_mps if self.transfer_speed_mps is not None else self.transfer_speed_kmh * KMH_TO_MPS

    @property
    def field_speed_mps_si(self) -> float | None:
        if self.field_speed_mps is not None:
            return self.field_speed_mps
        return None if self.field_speed_kmh is None else self.field_speed_kmh * KMH_TO_MPS

    @property
    def work_fuel_lps_si(self) -> float:
        return self.work_fuel_lps if self.work_fuel_lps is not None else self.work_fuel_lph * LPH_TO_LPS

    @property
    def transfer_fuel_lps_si(self) -> float:
        return self.transfer_fuel_lps if self.transfer_fuel_lps is not None else self.transfer_fuel_lph * LPH_TO_LPS


class FleetSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    operation: OperationSpec
    depot: LonLat | None = None
    vehicles: list[VehicleSpec] = Field(min_length=1)

    @field_validator("depot")
    @classmethod
    def _depot(cls, v):
        return None if v is None else _check_lonlat(v)

    @model_validator(mode="after")
    def _unique_names(self):
        seen: set[str] = set()
        for v in self.vehicles:
            if v.name in seen:
                raise ValueError(f"vehicle name {v.name!r} appears twice; names must be unique")
            seen.add(v.name)
        return self

    @model_validator(mode="after")
    def _tanks(self):
        op = self.operation
        tanks = [v.name for v in self.vehicles if v.capacity is not None]
        if tanks and op.rate_per_ha is None:
            raise ValueError(
                f"vehicle {tanks[0]!r} has a capacity but operation.rate_per_ha is missing: "
                "give the material per hectare (and operation.material: apply or collect)"
            )
        if op.rate_per_ha is not None:
            if not tanks:
                raise ValueError(
                    "operation.rate_per_ha is given but no vehicle has a capacity: give each "
                    "vehicle its tank or hopper size (capacity), or leave rate_per_ha out"
                )
            without = [v.name for v in self.vehicles if v.capacity is None]
            if without:
                raise ValueError(
                    f"vehicle {without[0]!r} has no capacity while the others carry material: "
                    "give every vehicle a capacity"
                )
            if op.material is None:
                raise ValueError("operation.rate_per_ha is given without operation.material: write apply or collect")
        elif op.material is not None:
            raise ValueError(f"operation.material is {op.material!r} but operation.rate_per_ha is missing")
        return self


@dataclass(frozen=True)
class VehicleParams:
    """One vehicle in SI units; start/end are WGS84 lon/lat (None = the depot)."""

    name: str
    work_speed_mps: float
    transfer_speed_mps: float
    work_fuel_lps: float
    transfer_fuel_lps: float
    start_lonlat: LonLat | None
    end_lonlat: LonLat | None
    capacity: float | None = None  # in the operation's unit; None: no tank
    shift_s: float | None = None  # longest working day; None: no limit
    idle_fuel_lps: float = DEFAULT_IDLE_FUEL_LPH * LPH_TO_LPS
    field_speed_mps: float | None = None  # inside plots; None: the working speed


@dataclass(frozen=True)
class Operation:
    """What the work does with material: ``apply`` (leaves full, runs empty) or ``collect``
    (leaves empty, fills), ``rate_per_m2`` of the worked area, refilled or unloaded at
    ``service_points_lonlat`` (None: the depot) in ``service_s`` per stop."""

    material: str | None = None
    rate_per_m2: float = 0.0
    unit: str = "L"
    service_s: float = DEFAULT_SERVICE_MIN * 60.0
    service_points_lonlat: tuple[LonLat, ...] | None = None

    @property
    def has_tanks(self) -> bool:
        return self.material is not None


@dataclass(frozen=True)
class Fleet:
    working_width_m: float
    headland_width_m: float | None
    turning_radius_m: float
    min_line_length_m: float | None
    depot_lonlat: LonLat | None
    vehicles: tuple[VehicleParams, ...]
    path: str
    headland: str = "last"  # last | first | any | skip (HEADLAND_MODES)
    operation: Operation = Operation()
    free_travel_max_m: float = DEFAULT_FREE_TRAVEL_MAX_M
    # caps on the transfer speed per road class (m/s; ROAD_CLASSES)
    road_speeds_mps: tuple[tuple[str, float], ...] = tuple(
        (k, v * KMH_TO_MPS) for k, v in DEFAULT_ROAD_SPEEDS_KMH.items()
    )

    @property
    def has_resources(self) -> bool:
        """Tanks or shifts: plans get service stops and day breaks."""
        return self.operation.has_tanks or any(v.shift_s is not None for v in self.vehicles)


def _loc(parts) -> str:
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif not str(p).startswith(("literal[", "tuple[")):  # pydantic's union branch names
            out += ("." if out else "") + str(p)
    return out


def _format_validation_error(err: ValidationError) -> tuple[str, str]:
    """One message for the first problem; an unknown key is named before a missing one."""
    errors = err.errors()
    extra = [e for e in errors if e["type"] == "extra_forbidden"]
    missing = [e for e in errors if e["type"] == "missing"]
    if extra:
        e = extra[0]
        key, where = str(e["loc"][-1]), _loc(e["loc"][:-1]) or "top level"
        known = _known_keys(e["loc"][:-1])
        close = difflib.get_close_matches(key, known, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        return f"{where}: unknown key {key!r}", f"{hint}known keys here: {', '.join(known)}"
    if missing:
        e = missing[0]
        return f"{_loc(e['loc'])}: required key is missing", "add it (see the fleet file format in the README)"
    e = errors[0]
    msg = e["msg"].removeprefix("Value error, ")
    if any(str(p).startswith("literal[") for p in e["loc"]) or e["loc"][-1:] in (("start",), ("end",)):
        msg, fix = "must be 'depot' or [lon, lat]", "write start: depot or start: [9.93, 56.99]"
    elif e["type"] == "tuple_type" or "tuple" in e["type"]:
        fix = "write it as [lon, lat]"
    elif not e["loc"] and ("rate_per_ha" in msg or "capacity" in msg):  # the tank keys together
        return f"operation: {msg}", "see the tank keys in the README (fleet file: tanks, hoppers and working days)"
    else:
        fix = "correct the value"
    return f"{_loc(e['loc']) or 'vehicles'}: {msg}", fix


def _known_keys(loc) -> list[str]:
    model = FleetSpec
    for p in loc:
        if isinstance(p, int):
            continue
        field = model.model_fields.get(str(p))
        if field is None:
            break
        ann = field.annotation
        inner = getattr(ann, "__args__", (ann,))[0] if getattr(ann, "__origin__", None) is list else ann
        if isinstance(inner, type) and issubclass(inner, BaseModel):
            model = inner
    return list(model.model_fields)


def load_fleet(path: str | Path) -> Fleet:
    """Read and validate a fleet YAML file. Raises InputError naming the key and the fix."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the fleet file ({exc.strerror})", path=path, fix="check the path") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "syntax error"
        raise InputError(f"not valid YAML: {problem}{where}", path=path, fix="correct the YAML syntax") from None
    if not isinstance(raw, dict):
        raise InputError(
            "a fleet file is a YAML mapping with 'operation' and 'vehicles'",
            path=path,
            fix="see the fleet file format in the README",
        )
    if raw.get("type") in ("FeatureCollection", "Feature"):
        raise InputError(
            "this is a GeoJSON field file, not a fleet file",
            path=path,
            fix="give the field file first and the fleet YAML second",
        )
    if "vehicles" in raw and not raw["vehicles"]:
        raise InputError("no vehicles", path=path, item="vehicles", fix="list at least one vehicle")
    try:
        spec = FleetSpec.model_validate(raw)
    except ValidationError as exc:
        item, fix = _format_validation_error(exc)
        raise InputError(item, path=path, fix=fix) from None
    op = spec.operation
    vehicles = tuple(
        VehicleParams(
            name=v.name,
            work_speed_mps=v.work_speed_mps_si,
            transfer_speed_mps=v.transfer_speed_mps_si,
            work_fuel_lps=v.work_fuel_lps_si,
            transfer_fuel_lps=v.transfer_fuel_lps_si,
            start_lonlat=None if v.start == "depot" else tuple(v.start),
            end_lonlat=None if v.end == "depot" else tuple(v.end),
            capacity=v.capacity,
            shift_s=None if v.shift_h is None else v.shift_h * 3600.0,
            idle_fuel_lps=v.idle_fuel_lph * LPH_TO_LPS,
            field_speed_mps=v.field_speed_mps_si,
        )
        for v in spec.vehicles
    )
    return Fleet(
        working_width_m=op.working_width_m,
        headland_width_m=op.headland_width_m,
        turning_radius_m=op.turning_radius_m,
        min_line_length_m=op.min_line_length_m,
        depot_lonlat=tuple(spec.depot) if spec.depot is not None else None,
        vehicles=vehicles,
        path=str(path),
        headland=op.headland,
        free_travel_max_m=op.free_travel_max_m,
        road_speeds_mps=tuple(
            (k, float(v) * KMH_TO_MPS) for k, v in {**DEFAULT_ROAD_SPEEDS_KMH, **(op.road_speeds_kmh or {})}.items()
        ),
        operation=Operation(
            material=op.material,
            rate_per_m2=0.0 if op.rate_per_ha is None else op.rate_per_ha / HA_M2,
            unit=op.unit,
            service_s=op.service_time_min * 60.0,
            service_points_lonlat=None
            if op.service_points == "depot"
            else tuple((float(a), float(b)) for a, b in op.service_points),
        ),
    )
