"""raftsweep: the Python client of a raftsweep server.

    import raftsweep
    c = raftsweep.Client()                 # RAFTSWEEP_SERVER, RAFTSWEEP_TOKEN(_FILE)
    sweep = c.submit("sweep.json")
    c.wait(sweep["id"])                    # progress bar until completed
    df = c.stats(sweep["id"], metric="domain_count")
    cal = c.calibrate("calibration.json")  # the parameters that fit measurements
    c.wait_calibration(cal["id"])
    points = c.calibration_points(cal["id"])  # J ± SE per point, best, region

See docs/python.md in the repository for the whole API.
"""

from .client import (
    DEFAULT_SERVER,
    CalibrationError,
    Client,
    RaftsweepError,
    SweepError,
    resolve_token,
)

__all__ = [
    "Client",
    "RaftsweepError",
    "SweepError",
    "CalibrationError",
    "resolve_token",
    "DEFAULT_SERVER",
]
__version__ = "0.3.0"
