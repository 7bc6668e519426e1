"""The farm's metric frame: its UTM zone, transforms both ways, and grid convergence."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely
from pyproj import CRS, Proj, Transformer
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info


@dataclass(frozen=True)
class FarmFrame:
    """UTM zone of a farm with transforms lon/lat <-> metres (always x=east, y=north)."""

    crs: CRS
    to_utm: Transformer
    to_lonlat: Transformer

    @classmethod
    def for_lonlat(cls, lon: float, lat: float) -> FarmFrame:
        """The UTM zone of (lon, lat) from PROJ's database (Norway/Svalbard exceptions included)."""
        return _frame_for_epsg(_utm_epsg(round(lon, 3), round(lat, 3)))

    @classmethod
    def for_crs(cls, crs: str) -> FarmFrame:
        """The frame of a CRS written as ``EPSG:xxxxx`` (a task graph's ``crs``)."""
        return _frame_for_epsg(int(str(crs).split(":")[-1]))

    @property
    def epsg(self) -> str:
        return f"EPSG:{self.crs.to_epsg()}"

    def project(self, geom):
        """lon/lat geometry (or array of them) -> UTM metres."""
        return shapely.transform(geom, lambda xy: np.column_stack(self.to_utm.transform(xy[:, 0], xy[:, 1])))

    def unproject(self, geom):
        """UTM geometry (or array) -> lon/lat."""
        return shapely.transform(geom, lambda xy: np.column_stack(self.to_lonlat.transform(xy[:, 0], xy[:, 1])))

    def xy(self, lonlat) -> np.ndarray:
        a = np.asarray(lonlat, dtype=float).reshape(-1, 2)
        return np.column_stack(self.to_utm.transform(a[:, 0], a[:, 1]))

    def lonlat(self, xy) -> np.ndarray:
        a = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack(self.to_lonlat.transform(a[:, 0], a[:, 1]))

    def grid_convergence_deg(self, lon: float, lat: float) -> float:
        """Meridian convergence at (lon, lat): grid bearing of true north is −this value.

        A true-north bearing β becomes the grid bearing β − γ.
        """
        return float(Proj(self.crs).get_factors(lon, lat).meridian_convergence)

    def true_to_grid_bearing(self, bearing_deg: float, lon: float, lat: float) -> float:
        return (bearing_deg - self.grid_convergence_deg(lon, lat)) % 360.0

    def grid_to_true_bearing(self, bearing_deg: float, lon: float, lat: float) -> float:
        return (bearing_deg + self.grid_convergence_deg(lon, lat)) % 360.0


@lru_cache(maxsize=256)
def _utm_epsg(lon: float, lat: float) -> int:
    infos = query_utm_crs_info(datum_name="WGS 84", area_of_interest=AreaOfInterest(lon, lat, lon, lat))
    return int(infos[0].code)


@lru_cache(maxsize=64)
def _frame_for_epsg(code: int) -> FarmFrame:
    crs = CRS.from_epsg(code)
    return FarmFrame(
        crs=crs,
        to_utm=Transformer.from_crs(4326, crs, always_xy=True),
        to_lonlat=Transformer.from_crs(crs, 4326, always_xy=True),
    )
