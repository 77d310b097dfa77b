"""Signature analysis for part recognition and measurement (Borangiu et al., section 6).

The paper's method, as the paper describes it:

1. the blob of the part in a picture, its centroid and its Minimal Inertia
   Axis (MIA), and scalar internal descriptors: compactness, eccentricity,
   roundness, the invariant (Hu) moments, the number of bays;
2. the object's *class* from those descriptors;
3. a signature: the *polar signature* (ruler lengths from the centroid at a
   fixed increment of angle, starting on the MIA) or the *linear offset
   signature* (ruler lengths across the part at set offsets along the MIA);
4. training over several instances of a "perfect" object: per ruler the
   mean, min, max and dispersion (max - min) / mean;
5. recognition: every trained object of the blob's class is checked ruler by
   ruler against its trained value +/- the *tolerance*; the object is
   recognized when the *percentage of verification* of rulers is in range
   (default 95 %), else the answer is void;
6. marked edges can be verified: a straight edge's angle to the MIA, a
   circular edge's radius.

Rulers are measured in pixels; for recognition across scales they are taken
relative to the square root of the blob's area (``normalize``), and the
tolerance is relative to each ruler's trained mean.

Beside it, the improved recognizer (:class:`ImprovedRecognizer`): the
centroid-distance signature and the triangle-area signature at three scales
of the outline resampled to 128 points, compared under every circular shift
and the mirror image (FFT cross-correlation), so that it does not depend on
the start point, rotation, scale or mirroring; the nearest trained instances
compared again by dynamic time warping of the aligned signatures; an answer
is void unless the nearest instance is near enough and clearly nearer than
the nearest instance of any other object. Both thresholds are calibrated on
the training data (leave-one-out for the known objects, leave-one-object-out
for unknown ones), not set by hand. OpenCV's ``matchShapes`` (Hu moments),
under the same nearest-instance rule and the same calibration, is the
library baseline (:class:`MatchShapesRecognizer`).

The modules: :mod:`~iiir.signatures.blobs` (the blob, descriptors, signatures),
:mod:`~iiir.signatures.paper` (the paper's method), :mod:`~iiir.signatures.improved`,
:mod:`~iiir.signatures.baselines` (``matchShapes``) and :mod:`~iiir.signatures.model`
(training, the model file).
"""
