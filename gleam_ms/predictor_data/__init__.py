"""Training and held-out data for the occupancy predictors, from rollouts of the FBE and Random baselines.

* :mod:`~gleam_ms.predictor_data.rollouts`: (input, target) pairs from rollouts on procedural training houses.
* :mod:`~gleam_ms.predictor_data.held_out`: how well trained predictors anticipate unseen cells on other houses.

It runs policies, so it sits above :mod:`gleam_ms.policies`; the predictors themselves
(:mod:`gleam_ms.predictors`) sit below, since UPEN and OccAnt run them.
"""
