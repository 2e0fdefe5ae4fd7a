"""``fuse`` in stages: a cascade that stops once the evidence so far is sure, members of one frame
in parallel threads, and the live frame prepared only as far as the cascade goes.

Stages: the members that share one XFeat pass (:class:`SharedXFeat`) are the
first stage, since one network pass serves both; every other member is a stage of its own,
in the order given. For the default members that is ``grief-xfeat:scale=0.5`` with
``snn-xfeat``, then ``grief-star-brief``: also their cost order per frame (docs/robot.md).

Cascade (``fuse:cascade=T``, one threshold, or ``T1|T2|...``, one per stage but the last):
after each stage the members run so far are fused exactly as ``fuse`` fuses all of them
(the others count as "no estimate"); when that partial fusion's confidence is at least the
stage's threshold its answer is returned, otherwise the next stage runs. After the last
stage the answer is the full fusion, so with every threshold above 1 (``cascade=none``, the
default of ``fuse:members=...``) the cascade is plain ``fuse``. ``Estimate.info["cascade"]``
says at which stage it stopped. The shipped thresholds and how they were fixed (on the other
data set) are in docs/fusion-confidence.md ("Cascade").

Threads (``tralign.load_method(spec, threads=N)``): the stages of a live frame run at once
in ``N`` threads, each preparing its members' share of the frame and comparing; the cascade
then picks the same answer it picks on one thread.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods.base import featureless
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np

SKIPPED = "not run: the cascade stopped before this member"
#: what runs XFeat in the default fuse's shared pass: onnxruntime, ~2x torch eager, estimates within 0.02 px of
#: torch's on every pair of both sets, day and night (docs/speed.md, "XFeat's network"). ``fuse:xfeat_runtime=torch``:
#: torch eager; ``fuse:members=...`` takes torch eager unless ``xfeat_runtime`` is given, so other fusions keep their answers.
XFEAT_RUNTIME = "onnx"


@dataclass(frozen=True)
class SharedXFeat:
    """Which member runs XFeat (``source``) and which take its features (``takers``)."""

    source: int
    takers: tuple[int, ...]

    @classmethod
    def plan(cls, members: list[Any]) -> SharedXFeat | None:
        from tralign.methods.features.learned import LearnedFeatureAligner
        from tralign.methods.snn import SNNAligner

        sources = [i for i, m in enumerate(members) if isinstance(m, LearnedFeatureAligner) and m.options.network == "xfeat"]
        takers = tuple(i for i, m in enumerate(members) if isinstance(m, SNNAligner) and m.takes_xfeat_features())
        return cls(sources[0], takers) if sources and takers else None

    def prepare(self, members: list[Any], images: list[np.ndarray], only: tuple[int, ...] | None = None) -> list[Any]:
        """Every member's preparation of its image (``images[i]`` for member ``i``; with ``only``,
        of those members only, the others None), XFeat once where its input is the grid a taker would make itself
        (1024x384 images through ``grief-xfeat:scale=0.5``: 512x192 both); a taker runs its own pass otherwise."""
        wanted = range(len(members)) if only is None else only
        prepared: list[Any] = [None] * len(members)
        from tralign.methods.features.networks import capture

        with capture() as box:
            prepared[self.source] = members[self.source].prepare(images[self.source])
        for i in wanted:
            if i in self.takers and "feats" in box and members[i].takes_xfeat_grid(images[i].shape[:2], box["input_hw"]):
                flat = featureless(to_gray(images[i]))
                prepared[i] = members[i].prepare_from_xfeat(images[i].shape[:2], box["feats"], box["input_hw"], flat)
            elif i != self.source:
                prepared[i] = members[i].prepare(images[i])
        return prepared


def check_xfeat_runtime(runtime: str) -> None:
    """Raise an ImportError naming the install command when ``runtime`` needs a missing package."""
    if runtime == "onnx":
        from tralign.methods.features.networks import require_onnx

        require_onnx("fuse's XFeat pass (xfeat_runtime=onnx; xfeat_runtime=torch needs no onnxruntime)")


def with_xfeat_runtime(members: list[str], runtime: str) -> str:
    """The fused spec's ``members`` with ``runtime`` (what runs XFeat's network) given to each
    ``grief-xfeat*`` member that does not set its own, so the shared pass runs on it."""
    out = []
    for member in members:
        base, *modifiers = member.split("&")  # a member's modifiers keep their own parameters
        if base.startswith("grief-xfeat") and "runtime=" not in base:
            base += (";" if ":" in base else ":") + f"runtime={runtime}"
        out.append("&".join([base, *modifiers]))
    return "|".join(out)


def parse_thresholds(value: Any, n_stages: int) -> tuple[float, ...] | None:
    """The cascade's stop thresholds, one per stage but the last; None for no cascade."""
    import numpy as np

    if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "off", "false", "")):
        return None
    if isinstance(value, bool):
        raise ConfigError("fuse: cascade takes a confidence threshold (cascade=0.8) or 'none', not a boolean")
    items = value if isinstance(value, (list, tuple)) else str(value).split("|")
    try:
        thresholds = [float(v) for v in items]
    except ValueError:
        raise ConfigError(f"fuse: cascade must be a threshold or thresholds separated by '|', not {value!r}") from None
    if len(thresholds) == 1:
        thresholds *= max(n_stages - 1, 1)
    if len(thresholds) != max(n_stages - 1, 1) or any(not np.isfinite(t) or t < 0 for t in thresholds):
        raise ConfigError(
            f"fuse: cascade needs {max(n_stages - 1, 1)} finite threshold(s) >= 0 for {n_stages} stages, not {value!r}"
        )
    return tuple(thresholds)


def member_stages(n_members: int, shared: Any) -> list[tuple[int, ...]]:
    """Member indices per stage: the XFeat-sharing members first, then each other member."""
    first = tuple(sorted({shared.source, *shared.takers})) if shared is not None else ()
    rest = [(i,) for i in range(n_members) if i not in first]
    return ([first] if first else []) + rest


def decide(
    fuse: Callable[..., Estimate],
    stages: list[tuple[int, ...]],
    thresholds: tuple[float, ...] | None,
    run_stage: Callable[[int], dict[int, Estimate]],
    n_members: int,
) -> Estimate:
    """Run the stages in order (``run_stage(k)`` gives stage ``k``'s members' estimates) until
    the partial fusion is sure or none is left."""
    estimates = [Estimate.none(SKIPPED) for _ in range(n_members)]
    for k in range(len(stages)):
        for i, est in run_stage(k).items():
            estimates[i] = est
        last = k == len(stages) - 1
        if thresholds is None:  # plain fuse: every stage, one fusion, as FusedAligner.compare
            if last:
                return fuse(estimates)
            continue
        fused = fuse(estimates)  # a member's evidence again at each stage: ~0.3 ms, kept out of FusedAligner.fuse
        if last or (fused.found and fused.confidence is not None and fused.confidence >= thresholds[k]):
            fused.info["cascade"] = {"stage": k + 1, "stages": len(stages)}
            return fused
    raise AssertionError("no stages")


def compare_prepared(aligner: Any, map_prep: tuple[Any, ...], live_prep: tuple[Any, ...]) -> Estimate:
    """The cascade on two prepared images (an evaluation's pairs)."""
    members = aligner.members

    def run_stage(k: int) -> dict[int, Estimate]:
        return {i: members[i].compare(map_prep[i], live_prep[i]) for i in aligner.stages[k]}

    return decide(aligner.fuse, aligner.stages, aligner.cascade, run_stage, len(members))


def compare_live(aligner: Any, map_prep: tuple[Any, ...], images: list[np.ndarray]) -> Estimate:
    """A live frame against a prepared map image, preparing each stage's members only when the
    stage runs (``images[i]``: member ``i``'s view of the frame); stages in parallel threads
    when ``aligner.threads > 1``."""
    members, shared = aligner.members, aligner.shared_xfeat

    def prepare_stage(k: int) -> tuple[dict[int, Any], int]:
        """Stage ``k``'s members' views of the frame, and the member compared in the stage's own thread
        when stages run in parallel: the shared XFeat pass's source where the stage has it, else its first."""
        stage = aligner.stages[k]
        if shared is not None and shared.source in stage:
            return dict(enumerate(shared.prepare(members, images, only=stage))), shared.source
        return {i: members[i].prepare(images[i]) for i in stage}, stage[0]

    def run_stage(k: int) -> dict[int, Estimate]:
        prepared, _ = prepare_stage(k)
        return {i: members[i].compare(map_prep[i], prepared[i]) for i in aligner.stages[k]}

    if aligner.threads <= 1 or len(aligner.stages) == 1:
        return decide(aligner.fuse, aligner.stages, aligner.cascade, run_stage, len(members))
    with ThreadPoolExecutor(min(aligner.threads, len(members)), thread_name_prefix="tralign-fuse") as pool:

        def run_stage_queued(k: int) -> dict[int, Estimate | Future[Estimate]]:
            # The shared XFeat stage is the longest (network, then two comparisons): its takers'
            # comparisons are queued for whichever thread is free first instead of waiting behind
            # the source's own (docs/robot.md, "Two threads").
            prepared, inline = prepare_stage(k)
            queued: dict[int, Estimate | Future[Estimate]] = {
                i: pool.submit(members[i].compare, map_prep[i], prepared[i]) for i in aligner.stages[k] if i != inline
            }
            queued[inline] = members[inline].compare(map_prep[inline], prepared[inline])
            return queued

        futures = [pool.submit(run_stage_queued, k) for k in range(len(aligner.stages))]
        done = [{i: v.result() if isinstance(v, Future) else v for i, v in f.result().items()} for f in futures]
    return decide(aligner.fuse, aligner.stages, aligner.cascade, lambda k: done[k], len(members))
