"""The feature-matching engine: alignment by keypoints and a histogram vote (thesis Algorithm 1,
GRIEF, BearNav). ``keypoints`` detects, selects and describes (steps 1-2), ``matching`` matches
(step 3), ``aligner`` gates and votes (steps 4-7, the vote itself in ``tralign.methods.peaks``);
``config`` holds the knobs, ``presets`` the preset builders and families, ``grief`` the GRIEF descriptor.

The pipeline for one pair is:

1. detect keypoints and keep the best ``n_features`` per image, either by detector
   response (``selection="response"``, as GRIEF's evaluation tool does) or by a binary
   search of the detector threshold until about ``n_features`` are found
   (``selection="threshold"``, the thesis's way). The two differ when the detector's
   threshold does not order keypoints the way its response does (ORB's FAST threshold,
   BRISK's AGAST score across octaves), and in cost: the search runs the detector ~10 times;
2. describe them (upright where the descriptor allows, ``upright=True``);
3. match with the descriptor's norm (Hamming for binary, L2 for float) using a
   cross-check, a ratio test, or both;
4. drop matches whose vertical displacement ``|dy|`` is ``max_dy`` or more;
5. vote the horizontal displacements ``dx = x_live - x_map`` into a histogram of
   ``bin_width``-px bins over ``[-vote_range, vote_range]``, tried at ``n_offsets``
   sub-bin offsets; the fullest bin wins;
6. the estimate is the mean ``dx`` of the matches in the winning bin, or, with
   ``inlier_radius`` set (BearNav), of the matches within that radius of the bin centre;
7. ``Estimate.confidence`` is the winner's distinctness ``1 - (R + 1) / (W + 1)``: ``W`` the
   votes in the winning bin, ``R`` those in the fullest bin whose centre is more than 35 px
   (the failure threshold) from the estimate, in the winning offset's histogram; the
   pseudo-count 1 keeps a one- or two-vote winner from looking certain
   (``tralign.methods.peaks.peak_distinctness``).

The returned shift follows tralign's convention: ``x_live - x_map`` in pixels.
"""
