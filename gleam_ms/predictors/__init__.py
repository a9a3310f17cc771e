"""Occupancy predictors shared by the UPEN and OccAnt baselines.

* :mod:`~gleam_ms.predictors.egocentric_input`: the network input, a world-aligned crop of the agent's map.
* :mod:`~gleam_ms.predictors.occupancy_net`: the UNet, its weight files and the anticipated global map.
* :mod:`~gleam_ms.predictors.training`: supervised training of one model or a bootstrapped ensemble.

Their training data comes from rollouts of the baselines (:mod:`gleam_ms.predictor_data`), which sits above the
policies; these modules sit below them, since UPEN and OccAnt run the predictors.
"""
