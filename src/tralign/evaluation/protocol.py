"""The fixed definitions of an evaluation that commands declare as option defaults: the failure
threshold, the groupings of a summary, and the ranking rule in words. Kept apart from
``metrics`` (which needs pandas) so that ``tralign --help`` does not import pandas."""

#: a pair fails when it has no estimate or ``|error|`` exceeds this many px (fixed a priori): GRIEF's threshold for
#: 1024 px wide images; for other widths scale it (``--threshold`` 35 x width / 1024, docs/fusion-confidence.md)
DEFAULT_THRESHOLD = 35.0
#: the ``--threshold`` options' help
THRESHOLD_HELP = "Failure threshold on |error| in px (35: GRIEF's, for 1024 px wide images; scale it with the width)."
GROUPINGS = ("condition", "sequence", "position", "tag")
#: the severities of the robustness benchmark's grid (:mod:`tralign.evaluation.robustness`)
DEFAULT_SEVERITIES = (0.3, 0.6, 0.9)

#: the track of a row whose method is labelled ``SPEC [TRACK]`` (issue 22); other rows are on this one
SINGLE_TRACK = "single"


def track_of(method: str) -> str:
    """The evaluation track of a method label: ``fuse [multi-experience]`` -> ``multi-experience``,
    ``fuse`` -> ``single``. Rows of different tracks are ranked apart, never against each other."""
    label = str(method)
    if label.endswith("]") and " [" in label:
        return label[label.rindex(" [") + 2 : -1]
    return SINGLE_TRACK


#: how :func:`tralign.evaluation.metrics.rank_methods` orders methods, in words for every page that shows a ranking
RANKING_RULE = (
    "methods are ranked by failure rate (no estimate or |error| > threshold, over all attempted pairs), "
    "then by median |error|, then by coverage; a method that abstains cannot rank first by being "
    "accurate on the few pairs it answers; rows of another track (METHOD [TRACK]) are ranked among their own track"
)
