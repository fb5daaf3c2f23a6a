"""Ways of choosing a grasp's force threshold and how to score them against the truth.

- `interval_fit`: the interval model of the outcome (slip below a, damage above b, sharpness
  s) fitted to censored labels (one recorded outcome at one recorded threshold per grasp),
  without frames: the same likelihood the interval head is trained on.
- `baselines`: what a lab would use without a model, learned from the training labels: the
  best single fixed threshold and the best threshold per object class (a lookup table).
- `feature_readout`: the same interval fitted as a function of a few measured numbers per
  grasp (the regularised interval head); the tactile readout and the benchmark's truth readout.
- `tactile`: the tactile readout's feature, the largest GelSight contact patch of the pinch, and
  its fit to the training labels (the `tactile` decision rule reads it).
- `scoring`: metrics that declining cannot game (success over all grasps, coverage, success
  over grasps made, distance from the true safe interval, calibration of p(safe)).
"""
