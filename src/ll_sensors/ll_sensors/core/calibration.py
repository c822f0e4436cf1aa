"""Per-module calibration of the real modules: bus channel -> module, counts -> pascals."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ll_description.core.share import share_file
from ll_description.core.vehicle import Vehicle, VehicleConfigError


@dataclass(frozen=True)
class Calibration:
    module_index: np.ndarray  # (n_channels,) index into the vehicle's modules for each channel
    offset: np.ndarray  # (n_channels,) counts
    gain: np.ndarray  # (n_channels,) Pa/count

    def to_pascal(self, raw: np.ndarray) -> np.ndarray:
        """Readings in the vehicle's module order (Pa)."""
        out = np.empty(self.module_index.size)
        out[self.module_index] = self.gain * (np.asarray(raw, dtype=float) - self.offset)
        return out

    def to_counts(self, pascal: np.ndarray) -> np.ndarray:
        """The inverse, for the emulator: vehicle-order pascals -> channel-order counts (rounded)."""
        return np.rint(np.asarray(pascal, dtype=float)[self.module_index] / self.gain + self.offset)

    @property
    def resolution(self) -> np.ndarray:
        return np.abs(self.gain)


def default_calibration_path() -> Path:
    return share_file("ll_sensors", "config/modules_calibration.yaml")


def load_calibration(path: str | Path | None, vehicle: Vehicle) -> Calibration:
    p = Path(path) if path else default_calibration_path()
    try:
        tree = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise VehicleConfigError(f"calibration: cannot read {p}: {exc.strerror}") from exc
    if not isinstance(tree, dict) or not isinstance(tree.get("channels"), list):
        raise VehicleConfigError(f"calibration {p}: needs a 'channels' list")
    default = tree.get("default") or {}
    tol = float(tree.get("port_tolerance", 0.005))
    index = {int(m): i for i, m in enumerate(vehicle.module_ids)}
    mods, offs, gains = [], [], []
    for ch, entry in enumerate(tree["channels"]):
        try:
            mid = int(entry["module_id"])
            off = float(entry.get("offset", default.get("offset")))
            gain = float(entry.get("gain", default.get("gain")))
        except (KeyError, TypeError, ValueError):
            raise VehicleConfigError(f"calibration {p}: channel {ch} needs module_id, offset and gain") from None
        if mid not in index:
            raise VehicleConfigError(f"calibration {p}: channel {ch}: module_id {mid} is not in the vehicle YAML")
        if not (math.isfinite(off) and math.isfinite(gain) and gain != 0.0):
            raise VehicleConfigError(f"calibration {p}: channel {ch}: offset and gain must be finite, gain != 0")
        i = index[mid]
        if "port" in entry:
            x, az = (float(v) for v in entry["port"])
            if (
                abs(x - vehicle.module_x[i]) > tol
                or abs(math.radians(az) - vehicle.module_azimuth[i]) * vehicle.radius > tol
            ):
                raise VehicleConfigError(
                    f"calibration {p}: module {mid} port [{x}, {az}] disagrees with the vehicle YAML "
                    f"[{vehicle.module_x[i]}, {math.degrees(vehicle.module_azimuth[i]):.1f}]"
                )
        mods.append(i)
        offs.append(off)
        gains.append(gain)
    if sorted(mods) != list(range(vehicle.n_modules)):
        raise VehicleConfigError(f"calibration {p}: every module of the vehicle needs exactly one channel")
    return Calibration(np.array(mods), np.array(offs), np.array(gains))
