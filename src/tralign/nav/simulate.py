"""Closed-loop repeat on real images: a unicycle robot steered by an aligner's estimates.

Unlike ``tralign.nav.steering`` (which replays recorded errors), here the method's own errors
change what the camera sees next. Model and approximations, stated so that results are read as
a comparison between methods, not a forecast for a particular robot:

* **Taught path.** A path with turns is taught at a constant speed ``speed`` (m/s): the taught
  angular velocity is ``turn_rate * sin(2 pi d / turn_period_m)`` at distance ``d``. The data
  sets record no geometry, so the places of a data set are laid along this path every
  ``place_spacing_m`` metres in their order (Stromovka: 101 places of one park path, season_00 =
  map, season_01 = live; Michigan: 5 places of a campus, session 01 = map, one of sessions 02-12 =
  live per run, treated as 5 places of one path: an approximation, the real places are far apart).
* **Robot.** A unicycle ``x' = v cos(theta), y' = v sin(theta), theta' = omega`` integrated every
  ``frame_step_m`` of taught travel; one camera frame per step; ``omega`` gets Gaussian actuation
  noise (``angular_noise``). It starts at a random place with a random lateral offset (up to
  ``y0_m``) and heading error (up to ``phi0_deg``).
* **Odometry** (which picks the map place and the taught command, as in BearNav) drifts: a
  per-run scale error ``N(0, odom_scale_sigma)`` plus a random walk of ``odom_noise_m`` per sqrt(m).
* **Live view.** The live-session image of the place nearest to the robot's *true* position,
  shifted horizontally so that its shift against its map image is what the robot's pose implies:
  ``s = (phi + y / depth_m) / rad_per_px`` px with ``rad_per_px = hfov / width`` (heading error
  ``phi`` and lateral offset ``y``, both positive to the left, move the scene right). The image's
  own annotated offset ``gt`` is removed first (the image is moved by ``s - gt``), so the aligner
  sees real appearance change (season, session, optional synthetic night) plus a known
  geometric offset; the annotation's own error (6-15 px, see the data README) remains. The shift
  keeps the image size: uncovered columns are filled with the image's median grey (a flat fill
  gives no features; replicated or mirrored borders would give false ones). A synthetic
  condition is rendered after the shift (the torch moves with the camera).
* **Controller.** :class:`tralign.nav.controller.RepeatController` (BearNav's law).
* **Lost.** A run ends when ``|y|`` exceeds ``corridor_m``.

Every run of one seed shares its initial pose and noise across methods (common random numbers),
so differences between methods come from their estimates. The summary, files, figures and
Markdown of a run are in :mod:`tralign.nav.simulate_results`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tralign.api import Map, Place
from tralign.datasets.base import Dataset
from tralign.errors import DataError
from tralign.nav.controller import Command, ControllerConfig, RepeatController, TaughtProfile
from tralign.nav.sim_config import SimConfig

# --- the taught path ----------------------------------------------------------------------------


class TaughtPath:
    """The path a profile drives from the origin, sampled every ``ds`` metres."""

    def __init__(self, profile: TaughtProfile, length_m: float, ds: float = 0.05):
        n = math.ceil(length_m / ds) + 1
        self.ds = ds
        self.s = np.arange(n) * ds
        heading = np.zeros(n)
        xy = np.zeros((n, 2))
        for i in range(1, n):
            forward, angular = profile.at(self.s[i - 1])
            heading[i] = heading[i - 1] + angular / max(forward, 1e-9) * ds
            mid = 0.5 * (heading[i] + heading[i - 1])
            xy[i] = xy[i - 1] + ds * np.array([math.cos(mid), math.sin(mid)])
        self.heading, self.xy = heading, xy

    def pose_at(self, s: float) -> tuple[float, float, float]:
        i = int(np.clip(round(s / self.ds), 0, len(self.s) - 1))
        return float(self.xy[i, 0]), float(self.xy[i, 1]), float(self.heading[i])

    def project(self, x: float, y: float, theta: float, near_s: float, window_m: float = 5.0) -> tuple[float, float, float]:
        """``(s, lateral, heading_error)`` of a pose: the nearest path point within ``window_m``
        of ``near_s`` (a window, so that a path passing near itself does not make it jump);
        lateral and heading error are positive to the left of the path."""
        lo = max(0, int((near_s - window_m) / self.ds))
        hi = min(len(self.s), int((near_s + window_m) / self.ds) + 1)
        d = self.xy[lo:hi] - np.array([x, y])
        i = lo + int(np.argmin(np.einsum("ij,ij->i", d, d)))
        h = self.heading[i]
        dx, dy = x - self.xy[i, 0], y - self.xy[i, 1]
        lateral = -math.sin(h) * dx + math.cos(h) * dy
        return float(self.s[i]), lateral, (theta - h + math.pi) % (2 * math.pi) - math.pi


def turning_profile(cfg: SimConfig, length_m: float) -> TaughtProfile:
    d = np.arange(0.0, length_m + cfg.frame_step_m, cfg.frame_step_m)
    angular = cfg.turn_rate * np.sin(2 * math.pi * d / cfg.turn_period_m)
    return TaughtProfile(np.column_stack([d, np.full_like(d, cfg.speed), angular]))


# --- the places and their live views ------------------------------------------------------------


@dataclass
class Traversal:
    """Map and live images of one live session, place by place along the path."""

    name: str
    map_paths: list[Path]
    live_paths: list[Path]
    gt: list[float]
    _cache: dict[tuple[int, bool], np.ndarray] = field(default_factory=dict, repr=False)

    def map_(self, spacing_m: float) -> Map:
        return Map([Place(k * spacing_m, path=p) for k, p in enumerate(self.map_paths)])

    def live(self, index: int, color: bool) -> np.ndarray:
        from tralign.images import load_image

        key = (index, color)
        if key not in self._cache:
            self._cache[key] = load_image(self.live_paths[index], color=color)
        return self._cache[key]


def traversals(dataset: Dataset) -> list[Traversal]:
    """One traversal per live sequence, places in position order; pairs without ground truth
    are left out (their geometric offset could not be removed)."""
    groups: dict[str, list[Any]] = {}
    for pair in dataset.pairs:
        if pair.gt_shift is not None and pair.position is not None:
            groups.setdefault(pair.sequence, []).append(pair)
    result = []
    for name in sorted(groups):
        pairs = sorted(groups[name], key=lambda p: p.position)
        result.append(
            Traversal(
                name, [p.map_image.path for p in pairs], [p.live_image.path for p in pairs], [float(p.gt_shift) for p in pairs]
            )
        )
    if not result:
        raise DataError("no pairs with ground truth and position to lay along a path", path=dataset.root)
    return result


def shift_image(img: np.ndarray, shift_px: float) -> np.ndarray:
    """The image with its content moved ``shift_px`` to the right (sub-pixel, bilinear), same
    size; uncovered columns take the image's median grey."""
    h, w = img.shape[:2]
    fill = np.median(img.reshape(-1, img.shape[2] if img.ndim == 3 else 1), axis=0)
    border = tuple(float(v) for v in fill)
    matrix = np.array([[1, 0, shift_px], [0, 1, 0]], dtype=np.float32)
    return cv2.warpAffine(img, matrix, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=border)


def render_live(
    trav: Traversal, index: int, true_shift: float, cfg: SimConfig, color: bool, rng: np.random.Generator
) -> np.ndarray:
    view = shift_image(trav.live(index, color), true_shift - trav.gt[index])
    if cfg.condition != "real":
        from tralign.images.conditions import TRANSFORMS

        view = TRANSFORMS.get(cfg.condition)(view, rng=rng, severity=cfg.severity)
    return view


# --- one closed-loop run ------------------------------------------------------------------------

#: ``observe(true_shift, place_index, odometry_m, rng) -> Command``: what the robot does at a frame
Observe = Callable[[float, int, float, np.random.Generator], Command]


@dataclass
class RunResult:
    frames: list[dict[str, Any]]
    lost: bool
    start_m: float

    def summary(self) -> dict[str, Any]:
        lateral = np.array([f["lateral_m"] for f in self.frames])
        found = np.array([f["estimate"] is not None for f in self.frames])
        steered = np.array([f["steered"] for f in self.frames], dtype=bool)
        latency = np.array([f["latency_ms"] for f in self.frames])
        return {
            "frames": len(self.frames),
            "lost": self.lost,
            "travelled_m": self.frames[-1]["s_m"] - self.start_m if self.frames else 0.0,
            "rms_lateral_m": float(np.sqrt(np.mean(lateral**2))) if len(lateral) else float("nan"),
            "max_lateral_m": float(np.max(np.abs(lateral))) if len(lateral) else float("nan"),
            "final_lateral_m": float(lateral[-1]) if len(lateral) else float("nan"),
            "no_estimate_share": float(1 - found.mean()) if len(found) else float("nan"),
            "held_share": float(1 - steered.mean()) if len(steered) else float("nan"),
            "median_latency_ms": float(np.median(latency)) if len(latency) else float("nan"),
        }


def initial_conditions(cfg: SimConfig, n_places: int, rng: np.random.Generator) -> dict[str, float]:
    """Start place, pose perturbation and odometry scale of one run (drawn first, so the same
    seed gives the same start whatever the method)."""
    last_start = max(0, n_places - cfg.places_per_run)
    return {
        "start_place": int(rng.integers(0, last_start + 1)),
        "y0": float(rng.uniform(-cfg.y0_m, cfg.y0_m)),
        "phi0": math.radians(float(rng.uniform(-cfg.phi0_deg, cfg.phi0_deg))),
        "odom_scale": float(rng.normal(0.0, cfg.odom_scale_sigma)),
    }


def run_closed_loop(
    path: TaughtPath,
    n_places: int,
    observe: Observe,
    cfg: SimConfig,
    rng: np.random.Generator,
    rad_per_px: float,
    start: dict[str, float] | None = None,
) -> RunResult:
    """Drive one run; ``observe`` turns the robot's true situation into a command."""
    start = start or initial_conditions(cfg, n_places, rng)
    s0 = start["start_place"] * cfg.place_spacing_m
    end = min(s0 + cfg.places_per_run * cfg.place_spacing_m, (n_places - 1) * cfg.place_spacing_m + 0.5 * cfg.place_spacing_m)
    px, py, h = path.pose_at(s0)
    x, y = px - math.sin(h) * start["y0"], py + math.cos(h) * start["y0"]
    theta = h + start["phi0"]
    odom, s = s0, s0
    frames: list[dict[str, Any]] = []
    lost = False
    for k in range(math.ceil((end - s0) / cfg.frame_step_m)):
        s, lateral, phi = path.project(x, y, theta, s)
        if s >= end:
            break
        place = int(np.clip(round(s / cfg.place_spacing_m), 0, n_places - 1))
        true_shift = (phi + lateral / cfg.depth_m) / rad_per_px
        t0 = time.perf_counter()
        cmd = observe(true_shift, place, odom, rng)
        est = cmd.estimate
        latency = est.info.get("latency_ms", (time.perf_counter() - t0) * 1000)
        frames.append(
            {
                "frame": k,
                "s_m": s,
                "odom_m": odom,
                "x_m": x,
                "y_m": y,
                "lateral_m": lateral,
                "heading_rad": phi,
                "place": place,
                "map_place": est.info.get("map_place"),
                "true_shift_px": true_shift,
                "estimate": est.shift,
                "confidence": est.confidence,
                "error_px": None if est.shift is None else est.shift - true_shift,
                # False where the taught command was kept: no estimate, or one below min_confidence
                "steered": bool(est.info.get("steered", est.found)),
                "angular": cmd.angular,
                "latency_ms": latency,
                "cpu_ms": est.info.get("cpu_ms", float("nan")),
            }
        )
        if abs(lateral) > cfg.corridor_m:
            lost = True
            break
        omega = cmd.angular + rng.normal(0.0, cfg.angular_noise)
        dt = cfg.frame_step_m / max(cmd.forward, 1e-9)
        mid = theta + 0.5 * omega * dt
        x += cmd.forward * dt * math.cos(mid)
        y += cmd.forward * dt * math.sin(mid)
        theta += omega * dt
        step = cmd.forward * dt
        odom += step * (1 + start["odom_scale"]) + rng.normal(0.0, cfg.odom_noise_m * math.sqrt(step))
    return RunResult(frames, lost, s0)


# --- many runs, methods and conditions ----------------------------------------------------------


def simulate_method(
    dataset: Dataset, method: str, cfg: SimConfig, runs: int, seed: int
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``runs`` seeded closed-loop runs of ``method`` on ``dataset``: (per-frame rows, per-run rows)."""
    from tralign.api import load_method

    aligner = load_method(method)
    travs = traversals(dataset)
    n_places = min(len(t.map_paths) for t in travs)
    length = n_places * cfg.place_spacing_m + 10  # margin: a run may end a little past the last place
    profile = turning_profile(cfg, length)
    path = TaughtPath(profile, length)
    controllers: dict[str, RepeatController] = {}
    frame_rows: list[dict[str, Any]] = []
    run_rows: list[dict[str, Any]] = []
    control = ControllerConfig(pixel_turn_gain=cfg.pixel_turn_gain, min_confidence=cfg.min_confidence)
    for run in range(runs):
        rng = np.random.default_rng([seed, run])
        start = initial_conditions(cfg, n_places, rng)
        trav = travs[int(rng.integers(0, len(travs)))]
        if trav.name not in controllers:
            controllers[trav.name] = RepeatController(aligner, trav.map_(cfg.place_spacing_m), profile, control)
        controller = controllers[trav.name]
        width = trav.live(0, aligner.method.color).shape[1]
        rad_per_px = math.radians(cfg.hfov_deg) / width
        color = aligner.method.color

        def observe(
            true_shift: float,
            place: int,
            odom: float,
            rng: np.random.Generator,
            trav: Traversal = trav,
            controller: RepeatController = controller,
            color: bool = color,
        ) -> Command:
            return controller.step(render_live(trav, place, true_shift, cfg, color, rng), odom)

        result = run_closed_loop(path, n_places, observe, cfg, rng, rad_per_px, start)
        labels = {
            "dataset": dataset.name,
            "method": method,
            "condition": cfg.condition,
            "min_confidence": cfg.min_confidence,
            "run": run,
            "seed": seed,
            "traversal": trav.name,
        }
        run_rows.append({**labels, **start, **result.summary()})
        frame_rows.extend({**labels, **f} for f in result.frames)
    return frame_rows, run_rows


__all__ = [
    "SimConfig",
    "TaughtPath",
    "Traversal",
    "render_live",
    "run_closed_loop",
    "shift_image",
    "simulate_method",
    "traversals",
    "turning_profile",
]
