"""Align with every view a robot has of a place: its experiences and its neighbours (issue 22).

``multi:inner=fuse`` wraps any method. Given a plain prepared map image it *is* that method
(a single pair). Given :class:`Views` (what :meth:`tralign.api.StreamingAligner.prepare_place`
builds from a map, and what the ``multi-experience`` / ``sequence`` evaluation tracks build) it
aligns the live image with each view and puts all the evidence on one shift axis.

A view is an image of the place with its ``offset = x_view - x_taught`` in pixels: 0 for the
taught image, the estimate tralign made when an experience was added (never ground truth), or
the estimate of a neighbouring map frame against the taught frame. With ``s_v = x_live -
x_view`` (the inner method's shift against view ``v``), the chained shift is::

    x_live - x_taught = s_v + offset_v          (sign convention x_live - x_map throughout)

Every member's evidence (votes, similarity curve) is moved by the view's offset and summed
(:func:`fuse_evidence`: the fusion engine's windows and refinement).
A view weighs ``base`` (1 for the place's own images, ``neighbour_weight ** |j|`` for the
neighbour ``j`` places away) times, with ``weighting=confidence``, the inner method's
confidence against that view (a view it cannot align weighs nothing).

``Estimate.confidence`` is the fused evidence's distinctness times the *agreement*: the share
of the views' base weight whose own chained shift lies within ``agree_px`` of the fused
shift (a view without an estimate does not agree). So five views that agree give the inner
method's confidence; one experience of five with a wrong offset is out-voted and costs a fifth.
``info["views"]`` lists each view's label, offset, chained shift, confidence and weight.

With one view (``k=0`` and no experiences) the result is the inner method's own estimate,
moved by that view's offset: nothing else changes.

``select=M`` (default: none, every view is used) first ranks the place's experiences by a cheap
whole-image similarity to the live image (:mod:`tralign.methods.similarity`: best normalised
cross-correlation over horizontal shifts of small blurred grey thumbnails) and aligns only with
the taught view (always kept: it is the reference frame) and the ``M`` most similar experiences
(VT&R3's choice of experiences, Paton et al. IROS 2016); ``select_by=recent`` keeps the
``M`` latest experiences instead (a control). Neighbours are never dropped. With
``M`` at least the number of experiences the result is exactly that of ``select`` unset. With
``select`` set, :meth:`ExperienceAligner.prepare` keeps the image's thumbnail next to the inner
method's preparation (:class:`Thumbed`).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError, DataError
from tralign.methods import METHODS
from tralign.methods.base import Aligner
from tralign.methods.fusion import FusedAligner
from tralign.methods.preset import Preset, signature_defaults, signature_types
from tralign.methods.similarity import check_select, choose
from tralign.registry import first_doc_line
from tralign.types import Estimate, finite_estimate

if TYPE_CHECKING:
    import numpy as np

WEIGHTINGS = ("confidence", "equal")
NEIGHBOUR_OFFSETS = ("aligned", "zero")


@dataclass(frozen=True)
class View:
    """One image of a place, prepared by the inner method, and how it relates to the taught image.

    ``offset`` is ``x_view - x_taught`` (px); ``base`` its weight before confidence; ``kind``
    is ``taught``, ``experience`` or ``neighbour``; ``label`` names it in ``info``.
    """

    prepared: Any
    offset: float = 0.0
    base: float = 1.0
    kind: str = "taught"
    label: str = ""


@dataclass(frozen=True)
class Views:
    """Every view of one place; a map "image" that only :class:`ExperienceAligner` compares."""

    views: tuple[View, ...]

    def __post_init__(self) -> None:
        if not self.views:
            raise ConfigError("a place needs at least one view (its taught image)")


@dataclass(frozen=True)
class Thumbed:
    """An image prepared by the inner method together with its similarity thumbnail (``select``)."""

    prepared: Any
    thumb: Any


def _unwrap(prepared: Any) -> Any:
    return prepared.prepared if isinstance(prepared, Thumbed) else prepared


class ExperienceAligner(Aligner):
    """The inner method against every view of a place, fused on one axis (module docstring)."""

    #: ``compare`` takes a place's :class:`Views`, not one prepared image: a modifier that reads or re-prepares the
    #: map image cannot wrap it (``make_method`` says to put the modifier on the inner method instead)
    takes_views = True

    def __init__(
        self,
        inner: Any = "grief-star-brief",
        k: int = 1,
        weighting: str = "confidence",
        neighbour_weight: float = 0.5,
        neighbour_offsets: str = "aligned",
        agree_px: float = 35.0,
        select: int | None = None,
        select_by: str = "similarity",
    ):
        if isinstance(inner, Aligner):
            method, spec = inner, inner.name or type(inner).__name__
        else:
            spec, method = _build_inner(str(inner))
        if isinstance(method, ExperienceAligner):
            raise ConfigError("multi: the inner method cannot itself be multi")
        if int(k) != k or k < 0:
            raise ConfigError(f"multi: k must be a whole number >= 0, not {k!r}")
        if weighting not in WEIGHTINGS:
            raise ConfigError(f"multi: weighting must be one of {', '.join(WEIGHTINGS)}, not {weighting!r}")
        if neighbour_offsets not in NEIGHBOUR_OFFSETS:
            raise ConfigError(
                f"multi: neighbour_offsets must be one of {', '.join(NEIGHBOUR_OFFSETS)}, not {neighbour_offsets!r}"
            )
        if not (0 <= float(neighbour_weight) <= 1) or not float(agree_px) > 0:
            raise ConfigError("multi: neighbour_weight must be in [0, 1] and agree_px > 0")
        self.inner_spec, self.inner = spec, method
        # The engine whose axis every view's evidence goes on: the inner fusion itself, or a
        # fusion of the inner method alone (same votes, same refinement).
        if isinstance(method, FusedAligner):
            if method.scales is not None:
                # its views' evidence is chained per member; a fusion with scales has every member three times
                raise ConfigError("multi: an inner fuse with scales is not supported (use it alone)")
            self.engine = method
        else:
            self.engine = FusedAligner(members=[spec])  # builds the method once more: only its axis is kept
            self.engine.members = [method]
        self.k = int(k)
        self.weighting = weighting
        self.neighbour_weight = float(neighbour_weight)
        self.neighbour_offsets = neighbour_offsets
        self.agree_px = float(agree_px)
        self.select, self.select_by = check_select(select, select_by)
        self.color = method.color
        self.name = "multi"

    def config(self) -> dict[str, Any]:
        return {
            "class": "ExperienceAligner",
            "inner": self.inner.config(),
            "k": self.k,
            "weighting": self.weighting,
            "neighbour_weight": self.neighbour_weight,
            "neighbour_offsets": self.neighbour_offsets,
            "agree_px": self.agree_px,
        } | ({} if self.select is None else {"select": self.select, "select_by": self.select_by})  # unset: as before select

    def prepare(self, img: np.ndarray) -> Any:
        if self.select is None:
            return self.inner.prepare(img)
        from tralign.methods.similarity import thumbnail

        return Thumbed(self.inner.prepare(img), thumbnail(img))

    def selected(self, kinds: list[str], thumbs: list[Any], live_thumb: Any) -> list[int]:
        """Indices of the views to align with: all of them without ``select``; else every view that
        is not an experience (the taught view, neighbours) and the ``select`` experiences whose
        thumbnails are most similar to ``live_thumb`` (:func:`tralign.methods.similarity.rank`), or
        with ``select_by=recent`` the last ``select`` experiences (views in time order; a control)."""
        return choose(kinds, thumbs, live_thumb, self.select, self.select_by)

    # -- one view ---------------------------------------------------------------------
    def member_estimates(self, view_prepared: Any, live_prepared: Any) -> list[Estimate]:
        """The engine members' estimates of ``x_live - x_view`` (one per member)."""
        view_prepared, live_prepared = _unwrap(view_prepared), _unwrap(live_prepared)
        if self.engine is self.inner:
            return self.engine.member_estimates(view_prepared, live_prepared)
        return [self.inner.compare(view_prepared, live_prepared)]

    def view_estimate(self, members: list[Estimate]) -> Estimate:
        """The inner method's estimate from its members' (what ``inner.compare`` returns)."""
        if self.engine is not self.inner:
            return members[0]
        if self.engine.cascade is not None:
            # inner=fuse;cascade=T answers at the first stage whose partial fusion is sure: the full fusion
            # differed from it (k=0 was not the inner method; offsets and weights came from another answer)
            from tralign.methods.fuse_stages import decide

            stages = self.engine.stages
            return decide(
                self.engine.fuse, stages, self.engine.cascade, lambda k: {i: members[i] for i in stages[k]}, len(members)
            )
        return self.engine.fuse(members)

    def compare(self, map_prepared: Any, live_prepared: Any) -> Estimate:
        if not isinstance(map_prepared, Views):
            return self.inner.compare(_unwrap(map_prepared), _unwrap(live_prepared))
        views = map_prepared.views
        if self.select is not None:
            if not isinstance(live_prepared, Thumbed) or not all(isinstance(v.prepared, Thumbed) for v in views):
                raise ConfigError("multi: with select, the views and the live image must be prepared by this aligner")
            keep = self.selected([v.kind for v in views], [v.prepared.thumb for v in views], live_prepared.thumb)
            views = tuple(views[i] for i in keep)
        return self.combine(views, [self.member_estimates(v.prepared, live_prepared) for v in views])

    def compare_live(self, map_prepared: Any, live_img: np.ndarray) -> Estimate:
        """``compare(map_prepared, prepare(live_img))`` with the same answer, in the inner method's
        ``threads`` (the streaming API's path, ``load_method(spec, threads=N)``). Without it the
        streaming API compared through :meth:`compare`, and ``load_method("multi:inner=fuse",
        threads=2)`` ran one thread (the threads were set on the inner ``fuse`` but never used).

        One image: the inner method's own ``compare_live`` (``fuse``'s stages in threads, the frame
        prepared as far as its cascade goes). A place's views with an inner ``fuse``: each stage
        prepares its members' share of the frame and compares them with every view in a thread of
        its own, so a member is never used by two threads at once, as in ``fuse`` itself. Any other
        inner method compares view after view."""
        if not isinstance(map_prepared, Views):
            inner_live = getattr(self.inner, "compare_live", None)
            if inner_live is not None:
                return inner_live(_unwrap(map_prepared), live_img)
            return self.inner.compare(_unwrap(map_prepared), self.inner.prepare(live_img))
        fuse = self.engine
        if fuse is not self.inner or fuse.threads <= 1 or len(fuse.stages) == 1:
            return self.compare(map_prepared, self.prepare(live_img))
        views = map_prepared.views
        if self.select is not None:
            from tralign.methods.similarity import thumbnail

            if not all(isinstance(v.prepared, Thumbed) for v in views):
                raise ConfigError("multi: with select, the views and the live image must be prepared by this aligner")
            keep = self.selected([v.kind for v in views], [v.prepared.thumb for v in views], thumbnail(live_img))
            views = tuple(views[i] for i in keep)
        # the mimic members' re-toned maps first, in this thread: they prepare members the stages also use
        maps = [fuse.retoned_map(_unwrap(v.prepared), live_img) for v in views]

        def run_stage(stage: tuple[int, ...]) -> dict[int, list[Estimate]]:
            live = fuse.prepare_members(live_img, only=stage)
            return {i: [fuse.members[i].compare(m[i], live[i]) for m in maps] for i in stage}

        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(fuse.threads, len(fuse.stages)), thread_name_prefix="tralign-multi") as pool:
            by_member = {i: ests for part in pool.map(run_stage, fuse.stages) for i, ests in part.items()}
        return self.combine(views, [[by_member[i][v] for i in range(len(fuse.members))] for v in range(len(views))])

    # -- all views --------------------------------------------------------------------
    def view_weight(self, view: View, estimate: Estimate) -> float:
        if not estimate.has_evidence:
            return 0.0
        if self.weighting == "equal":
            return view.base
        confidence = estimate.evidence_confidence
        return view.base * (1.0 if confidence is None else float(confidence))

    def combine(
        self,
        views: tuple[View, ...] | list[View],
        members: list[list[Estimate]],
        singles: list[Estimate] | None = None,
    ) -> Estimate:
        """The fused estimate from each view's member estimates (``members[v]``, engine order).

        ``singles[v]`` is the inner method's estimate against view ``v`` (computed from
        ``members[v]`` when not given). Evaluation passes estimates it keeps between pairs;
        :meth:`compare` computes them: both give the same estimate for the same views.
        """
        if not views:
            return Estimate.none("no view of the place could be compared")
        singles = [self.view_estimate(m) for m in members] if singles is None else singles
        chained = [shifted_estimate(est, v.offset) for est, v in zip(singles, views, strict=True)]
        if len(views) == 1:
            only = chained[0]
            info = {**only.info, "views": [_view_info(views[0], only, 1.0)], "agreement": 1.0 if only.found else 0.0}
            return dataclasses.replace(only, info=info)  # a copy: the estimate may be kept by the caller
        weights = [self.view_weight(v, e) for v, e in zip(views, singles, strict=True)]
        entries, entry_weights, offsets, labels = [], [], [], []
        for v, w, ms in zip(views, weights, members, strict=True):
            for member_weight, est, spec in zip(self.engine.weights, ms, self.engine.member_specs, strict=True):
                entries.append(est)
                entry_weights.append(w * float(member_weight))
                offsets.append(v.offset)
                labels.append(f"{v.label}/{spec}")
        fused = fuse_evidence(self.engine, entries, entry_weights, offsets, labels)
        view_info = [_view_info(v, c, w) for v, c, w in zip(views, chained, weights, strict=True)]
        total = sum(v.base for v in views)
        if not fused.found:
            fused.info = {**fused.info, "views": view_info, "agreement": 0.0}
            return fused
        assert fused.shift is not None
        agree = sum(
            v.base
            for v, c in zip(views, chained, strict=True)
            if c.shift is not None and c.found and abs(float(c.shift) - fused.shift) <= self.agree_px
        )
        agreement = agree / total if total > 0 else 0.0
        fused.confidence = None if fused.confidence is None else float(fused.confidence) * agreement
        fused.info = {**fused.info, "views": view_info, "agreement": agreement}
        return fused

    # -- neighbours -------------------------------------------------------------------
    def neighbour_base(self, steps: int) -> float:
        """Base weight of the map frame ``steps`` places from the nominal one."""
        return self.neighbour_weight ** abs(int(steps))

    def neighbour_offset(self, taught_prepared: Any, neighbour_prepared: Any) -> float | None:
        """``x_neighbour - x_taught`` (px): 0 with ``neighbour_offsets=zero``, else the inner
        method's estimate of the neighbour frame against the taught frame (None: no estimate)."""
        if self.neighbour_offsets == "zero":
            return 0.0
        # a NaN offset made a view whose every chained shift was NaN (the evaluation's tracks drop it too)
        return finite_estimate(self.view_estimate(self.member_estimates(taught_prepared, neighbour_prepared))).shift


# --- evidence of several views on one axis: FusedAligner.fuse with offsets and weights per entry ---
# Outside fusion.py, through FusedAligner's public fuse(), so that changes to the fusion apply here unchanged.


def shifted_estimate(est: Estimate, offset: float) -> Estimate:
    """``est`` with all its evidence moved by ``offset`` px: votes (``info["dx"]``), curve and shift.

    Chaining: if ``est`` is ``x_live - x_view`` and ``offset`` is ``x_view - x_taught``, the
    result is ``x_live - x_taught`` (tralign's sign convention, ``x_live - x_map``, on both).
    """
    import numpy as np

    if not est.has_evidence or offset == 0:
        return est
    info = dict(est.info)
    if "dx" in info:
        info["dx"] = np.asarray(info["dx"], dtype=np.float64) + offset
    if info.get("peak_curve") is not None:
        xs, ys = info["peak_curve"]
        info["peak_curve"] = (np.asarray(xs, dtype=np.float64) + offset, ys)
    curve = None if est.curve is None else (np.asarray(est.curve[0], dtype=np.float64) + offset, est.curve[1])
    histogram = None if est.histogram is None else (np.asarray(est.histogram[0], dtype=np.float64) + offset, est.histogram[1])
    return Estimate(
        shift=None if est.shift is None else est.shift + offset,
        score=est.score,
        confidence=est.confidence,
        n_matches=est.n_matches,
        n_inliers=est.n_inliers,
        reason=est.reason,
        info=info,
        histogram=histogram,
        curve=curve,
    )


def fuse_evidence(
    engine: FusedAligner,
    estimates: list[Estimate],
    weights: list[float],
    offsets: list[float],
    labels: list[str] | None = None,
) -> Estimate:
    """Fuse any number of estimates on ``engine``'s shift axis, each moved by its offset first.

    ``estimates[i]`` is ``x_live - x_view`` of some view, ``offsets[i]`` that view's
    ``x_view - x_ref``: the result is ``x_live - x_ref``, fused as :meth:`FusedAligner.fuse`
    fuses members (same windows, normalisation, refinement, confidence), with ``weights[i]``
    in place of the member weights. All weights 0 (or no evidence): "no estimate".
    """
    import numpy as np

    if not len(estimates) == len(weights) == len(offsets):
        raise ValueError(f"{len(estimates)} estimates, {len(weights)} weights, {len(offsets)} offsets")
    w = np.asarray(weights, dtype=np.float64)
    if len(w) == 0 or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        return Estimate.none("no view with a positive weight")
    view = copy.copy(engine)  # the same axis and settings; only the entries differ
    view.weights = w
    view.member_specs = list(labels) if labels is not None else [f"view{i}" for i in range(len(estimates))]
    return view.fuse([shifted_estimate(e, float(o)) for e, o in zip(estimates, offsets, strict=True)])


def _build_inner(spec: str) -> tuple[str, Aligner]:
    """The inner method of a ``multi:inner=SPEC`` spec, whose own parameters are written with
    ``;`` (the outer spec splits on ``,``): ``inner=sift;n_features=800``, and its modifiers with
    ``&`` (the outer spec splits on ``+``): ``inner=grief-xfeat&lit``, as a fusion's members are. A
    fusion's members already use ``;`` for theirs (``inner=fuse:members=sift:n_features=800;ratio=0.8|ncc``),
    so the spec is tried as written first."""
    from tralign.methods import make_method

    spec = spec.replace("&", "+")
    try:
        return spec, make_method(spec)
    except ConfigError:
        if ";" not in spec:
            raise
        spec = spec.replace(";", ",")
        head, plus, rest = spec.partition("+")
        if ":" not in head:  # inner=sift;n_features=800: the first ';' opens the parameters (else 'sift,n_...' was a name)
            spec = head.replace(",", ":", 1) + plus + rest
        return spec, make_method(spec)


def place_views(aligner: ExperienceAligner, taught: Any, place: Any, prepare: Callable[[np.ndarray, str], Any]) -> Views:
    """The views of a :class:`tralign.api.Place`: its taught image (prepared: ``taught``), its
    experiences and its neighbours within ``aligner.k`` (``prepare(img, what)`` prepares one).
    A neighbour the method cannot place against the taught image is left out."""
    from tralign.datasets.experiences import no_overlap

    views = [View(taught, 0.0, 1.0, "taught", "taught")]
    for exp in place.experiences:
        img = exp.load(color=aligner.color)
        # add_experience and a map folder's index check it; an Experience built by hand comes here unchecked
        if why := no_overlap(float(exp.offset), img.shape[1]):
            raise DataError(f"experience {exp.label}: offset {exp.offset!r} px {why}", path=exp.path)
        prepared = prepare(img, f"experience {exp.label}")
        views.append(View(prepared, float(exp.offset), 1.0, "experience", exp.label))
    for steps, neighbour in place.neighbours:
        if abs(steps) > aligner.k:
            continue
        prepared = prepare(neighbour.load(color=aligner.color), f"map place {neighbour.index}")
        offset = aligner.neighbour_offset(taught, prepared)
        if offset is not None:
            views.append(View(prepared, offset, aligner.neighbour_base(steps), "neighbour", f"{steps:+d}"))
    return Views(tuple(views))


def _view_info(view: View, chained: Estimate, weight: float) -> dict[str, Any]:
    return {
        "label": view.label,
        "kind": view.kind,
        "offset": view.offset,
        "shift": chained.shift,
        "confidence": chained.confidence,
        "weight": weight,
    }


def multi_preset(**params: Any) -> ExperienceAligner:
    """Any method (inner=SPEC, default grief-star-brief) against a place's taught image, experiences and +-k neighbours,
    chained to the taught image and fused on one axis"""
    return ExperienceAligner(**params)


def _inner_available(inner: str = "grief-star-brief") -> None:
    METHODS.get(str(inner).split(":")[0]).available()


METHODS.register(
    "multi",
    Preset(
        "multi",
        multi_preset,
        doc=first_doc_line(multi_preset),
        defaults=signature_defaults(ExperienceAligner),
        # the scalars converted as every method's are (k=abc was a ValueError traceback); inner (Any) passes as parsed
        param_types=signature_types(ExperienceAligner),
        check=_inner_available,
        family="fusion",
    ),
)
