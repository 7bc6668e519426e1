"""farmroute: plan multi-vehicle field operations (EDVRP) from field maps."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("farmroute")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
