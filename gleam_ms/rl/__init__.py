"""PPO training of GLEAM policies through stable-baselines3.

- :mod:`gleam_ms.rl.encoders`: SB3 feature extractors (LocoTransformer, U-Net, CNN; semantic /
  probabilistic / binary map inputs) and :func:`make_policy_kwargs`.
- :mod:`gleam_ms.rl.wrappers`: :class:`FlattenGleamObservation`, :class:`EpisodeCoverageAUC`,
  :class:`FixedStartWrapper`; the flat observation itself (:func:`flatten_observation`,
  :func:`flat_observation_space`) is :mod:`gleam_ms.policies.flat_observation`, shared with evaluation.
- :mod:`gleam_ms.rl.vec_env`: :func:`make_vec_env` (SubprocVecEnv on CPU, :class:`ManiSkillSB3VecEnv` on GPU).
- :mod:`gleam_ms.rl.callbacks`, :mod:`gleam_ms.rl.checkpoints`: metrics logging, progress bar,
  atomic resumable checkpoints, graceful Ctrl-C.

The training script is ``examples/train_ppo.py``; see ``docs/training.md``.
"""

from gleam_ms.policies.flat_observation import flat_observation_space, flatten_observation
from gleam_ms.rl.encoders import (CNNExtractor, LocoTransformerExtractor, UNetExtractor, count_parameters,
                                  make_policy_kwargs)

__all__ = ["CNNExtractor", "LocoTransformerExtractor", "UNetExtractor", "count_parameters", "make_policy_kwargs",
           "flat_observation_space", "flatten_observation"]
