"""hitme stage: annotate - bounce points and times from overhead footage, then a person's review.

Modules, in the order of the automatic pass (``annotate bounces``, docs/annotate.md):

``pipeline``
    :func:`~annotate.pipeline.annotate_bounces`, the one library call: decode pass, fit
    throws, pool drag, table, summary.
``video``
    The container header, and the frames as YUV 4:2:0 :class:`hitme.video.Frame` (PyAV),
    each decoded once, with its real timestamp.
``corners``, ``pose``, ``rectification``, ``lenscheck``, ``selfcal``, ``drift``
    Tag corners matched to grid.json and the floor-to-image homography; the PnP pose and
    its covariance; the camera from the tags (PnP, calibration) and the floor covariance it
    implies; without a camera file, a lens beyond the pinhole model refused and the focal
    length self-calibrated from the tags and the flights, its sigma carried into the
    bounces; the camera must not move.
``ball``
    The ball detector: running background, chroma alpha matte, sub-pixel centre and radius.
``throws``
    Detections cut into throws (:class:`~annotate.throws.Track`), the frames a fit can use,
    the exposure from motion blur.
``fitconfig``, ``layout``
    The fit's settings; the named positions in a throw's parameter vector.
``trajectory``
    The forward model (eq. 10 plus first-order drag, the sphere's image over the
    exposure) and its Jacobian.
``initial``
    Rough 3D centres by back-projection and the candidate bounces.
``fit``
    The robust least-squares problem of one throw and its covariance.
``selection``
    Which bounces a throw has: add a missed bounce, prune spurious ones
    (:func:`~annotate.selection.fit_throw`).
``readout``, ``flicker``, ``throwfits``
    The rolling shutter's readout (given or estimated with its sigma); mains flicker and
    exposure steps measured from the footage; every throw's fit at its rows' times.
``audio``
    Bounce times refined by the impact sounds.
``debug``
    ``--debug`` pictures and tables.
``review``
    A person's review: :func:`~annotate.review.run_review`, the one call; what to review
    first; rejections kept.
``review_decisions``
    A person's decisions and applying them to the table.
``panels``, ``contact_motion``, ``floorview``
    The rectified views around each bounce; where a bounce puts the ball near its contact.
``panel_drawing``, ``review_window``, ``review_sheet``
    Drawing a view, the interactive window, the PDF review sheet.
``review_server``, ``review_routes``, ``review_session``, ``review_state``, ``review_frames``,
``review_views``
    ``--serve``: the local web page, its routes, a person's gestures as decisions, the
    decision log (undo, resume), the frame cache, the views and the detection track.
``cli``, ``errors``
    The console edge and the stage's exceptions.
"""
