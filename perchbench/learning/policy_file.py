"""The shipped policy file: an ``.npz`` with the actor's weights and a JSON metadata string (no torch).

Arrays: ``W0, b0, W1, b1, W2, b2`` (``torch.nn.Linear`` layout, W of shape (out, in)), ``log_std`` (4,)
and ``metadata`` (a 0-d string array holding JSON) with at least::

    format: "perchbench-policy"      version: 1
    obs_size: 18 (21 when surface-conditioned)   act_size: 4
    env: the EnvConfig it was trained in (dt_s, integrator, ..., incline_range_deg)
    vehicle: Vehicle.to_dict() of the vehicle it was trained for
    train_config, command, seed, log_summary

A missing, corrupt or mismatched file raises :class:`~perchbench.errors.UserInputError` naming the file
and the problem; :func:`check_vehicle` warns when the policy is used on another vehicle.

The ``rl`` planner and the ``policy`` tracker name their policy by a ``policy`` setting: a path, or one
of the three shipped policies, ``"nominal"`` (also ``""``, :data:`SHIPPED_POLICY`), ``"randomized"``
(:data:`RANDOMIZED_POLICY`), both for the wall, and ``"surfaces"`` (:data:`SURFACE_POLICY`, conditioned
on the surface's incline); :func:`resolve_policy` loads it (once per version of the file) and
:func:`policy_vehicle` gives the vehicle it was trained for.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib.resources import files
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.learning.numpy_policy import NumpyPolicy
from perchbench.problem.task import CONDITION_SIZE, OBS_SIZE
from perchbench.problem.vehicle import Vehicle, vehicle_from_dict

FORMAT = "perchbench-policy"
VERSION = 1
ACT_SIZE = 4

SHIPPED_POLICY = Path(str(files("perchbench.planners").joinpath("rl_policy.npz")))
"""The policy trained on the nominal model (package data beside the ``rl`` planner): ``"nominal"``, and
``""``, the ``policy`` tracker's default."""

RANDOMIZED_POLICY = Path(str(files("perchbench.planners").joinpath("rl_policy_randomized.npz")))
"""The policy trained under a randomised plant (``perchbench/learning/train_robust.toml``, seed 0):
``"randomized"``, the ``rl`` planner's default."""

SURFACE_POLICY = Path(str(files("perchbench.planners").joinpath("rl_policy_surfaces.npz")))
"""The surface-conditioned policy (``perchbench/learning/train_surfaces.toml``, seed 0): ``"surfaces"``,
the ``rl`` planner's policy off the wall."""

PACKAGED_POLICIES = {"": SHIPPED_POLICY, "nominal": SHIPPED_POLICY, "randomized": RANDOMIZED_POLICY,
                     "surfaces": SURFACE_POLICY}
"""The names a ``policy`` setting may give instead of a path."""


@dataclass
class PolicyFile:
    """A loaded policy: ``weights`` [(W, b)], ``log_std`` (4,), ``metadata`` (dict)."""

    weights: list[tuple[np.ndarray, np.ndarray]]
    log_std: np.ndarray
    metadata: dict

    def numpy_policy(self) -> NumpyPolicy:
        return NumpyPolicy(self.weights)

    @property
    def env(self) -> dict:
        return self.metadata["env"]

    @property
    def incline_range_deg(self) -> tuple[float, float] | None:
        """The inclines (deg) a surface-conditioned policy was trained over; None for a wall policy."""
        inclines = self.env.get("incline_range_deg") or []
        return (float(inclines[0]), float(inclines[1])) if len(inclines) == 2 else None


def save_policy(path: str | Path, weights, log_std, metadata: dict) -> Path:
    """Write ``path`` (.npz); ``metadata`` gets ``format``, ``version``, sizes added."""
    path = Path(path)
    obs_size = int(np.asarray(weights[0][0]).shape[1])
    meta = {"format": FORMAT, "version": VERSION, "obs_size": obs_size, "act_size": ACT_SIZE, **metadata}
    arrays = {}
    for i, (w, b) in enumerate(weights):
        arrays[f"W{i}"] = np.asarray(w, dtype=np.float64)
        arrays[f"b{i}"] = np.asarray(b, dtype=np.float64)
    arrays["log_std"] = np.asarray(log_std, dtype=np.float64)
    arrays["metadata"] = np.array(json.dumps(meta))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def load_policy(path: str | Path) -> PolicyFile:
    """Read and validate a policy file; raises :class:`UserInputError` on any problem."""
    path = Path(path)
    where = f"policy file {path}"
    if not path.is_file():
        raise UserInputError(f"{where} not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise UserInputError(f"{where} is not a readable .npz policy ({type(err).__name__}: {err})") from None
    if "metadata" not in arrays:
        raise UserInputError(f"{where}: no 'metadata' entry; not a perchbench policy")
    try:
        meta = json.loads(str(arrays["metadata"]))
    except (json.JSONDecodeError, TypeError) as err:
        raise UserInputError(f"{where}: metadata is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise UserInputError(f"{where}: metadata format is {meta.get('format') if isinstance(meta, dict) else meta!r}, "
                             f"expected '{FORMAT}'")
    if meta.get("version") != VERSION:
        raise UserInputError(f"{where}: policy format version {meta.get('version')} is not supported (expected {VERSION})")
    for key in ("env", "vehicle"):
        if not isinstance(meta.get(key), dict):
            raise UserInputError(f"{where}: metadata lacks the '{key}' table")
    env = meta["env"]
    dt = env.get("dt_s")
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0 < dt <= 0.1:
        raise UserInputError(f"{where}: metadata env.dt_s must be a control period in (0, 0.1] s, got {dt!r:.40}")
    if env.get("integrator") not in ("euler", "rk4"):
        raise UserInputError(f"{where}: metadata env.integrator must be 'euler' or 'rk4', got {env.get('integrator')!r:.40}")
    trained = dict(meta["vehicle"])
    trained.pop("gravity_mps2", None)
    vehicle_from_dict(trained, f"{where}: metadata vehicle")
    inclines = env.get("incline_range_deg") or []
    if not (isinstance(inclines, list) and len(inclines) in (0, 2) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in inclines)
            and (not inclines or 0 <= inclines[0] <= inclines[1] <= 180)):
        raise UserInputError(f"{where}: metadata env.incline_range_deg must be [] or [low, high] within [0, 180] deg, "
                             f"got {inclines!r:.40}")
    expected = OBS_SIZE + (CONDITION_SIZE if inclines else 0)
    if meta.get("obs_size") != expected or meta.get("act_size") != ACT_SIZE:
        raise UserInputError(f"{where}: observation/action sizes {meta.get('obs_size')}/{meta.get('act_size')} "
                             f"do not match this perchbench ({expected}/{ACT_SIZE}"
                             f"{' for a surface-conditioned policy' if inclines else ''})")
    weights = []
    i = 0
    while f"W{i}" in arrays:
        if f"b{i}" not in arrays:
            raise UserInputError(f"{where}: layer {i} has weights W{i} but no bias b{i}")
        weights.append((arrays[f"W{i}"], arrays[f"b{i}"]))
        i += 1
    if len(weights) < 1:
        raise UserInputError(f"{where}: no layers (W0, b0, ...) in the file")
    size = expected
    for k, (w, b) in enumerate(weights):
        if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
            raise UserInputError(f"{where}: layer {k} has shapes W {w.shape}, b {b.shape}; expected W (out, {size}), b (out,)")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise UserInputError(f"{where}: layer {k} has non-finite weights")
        size = w.shape[0]
    if size != ACT_SIZE:
        raise UserInputError(f"{where}: the last layer has {size} outputs, expected {ACT_SIZE} motor actions")
    log_std = arrays.get("log_std", np.zeros(ACT_SIZE))
    return PolicyFile(weights, np.asarray(log_std, dtype=float), meta)


def check_vehicle(policy: PolicyFile, vehicle: Vehicle, path: str | Path = "") -> bool:
    """Warn (``UserWarning``) when ``vehicle`` differs from the one the policy was trained for."""
    trained = policy.metadata.get("vehicle", {})
    if trained == json.loads(json.dumps(vehicle.to_dict())):
        return True
    diff = sorted(k for k in set(trained) | set(vehicle.to_dict())
                  if k != "name" and trained.get(k) != json.loads(json.dumps(vehicle.to_dict())).get(k))
    if not diff:
        return True
    warnings.warn(f"policy {path} was trained for vehicle '{trained.get('name')}' and is used on "
                  f"'{vehicle.name}' (differs in {', '.join(diff)}); expect it to fly worse", UserWarning, stacklevel=2)
    return False


@lru_cache(maxsize=8)
def _cached_policy(path: str, mtime: float) -> PolicyFile:
    return load_policy(path)


def resolve_policy(path_text: str, vehicle, warn: bool = True) -> tuple[PolicyFile, Path]:
    """The policy named by a config value (a name of :data:`PACKAGED_POLICIES` or a path), checked
    against ``vehicle`` (warns unless ``warn`` is false)."""
    path = PACKAGED_POLICIES.get(path_text) or Path(path_text)
    mtime = path.stat().st_mtime if path.exists() else 0.0
    policy = _cached_policy(str(path), mtime)
    if warn:
        check_vehicle(policy, vehicle, path)
    return policy, path


def policy_vehicle(policy: PolicyFile, path: Path):
    """The vehicle a policy was trained for, from its metadata."""
    data = dict(policy.metadata["vehicle"])
    gravity = data.pop("gravity_mps2", None)
    vehicle = vehicle_from_dict(data, f"vehicle in the metadata of policy {path}")
    return vehicle if gravity is None else replace(vehicle, gravity_mps2=float(gravity))
