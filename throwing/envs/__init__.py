"""Gymnasium (1.x) environments of the throwing task; importing this package registers them.

- ``throwing/Throw-v0`` (:class:`~throwing.envs.throw.ThrowEnv`): one throw per episode, the
  action is the motion's 33 numbers scaled to [-1, 1];
- ``throwing/ThrowLatent-v0`` (:class:`~search.latent_env.ThrowLatentEnv`): the action is the
  latent z of a trained generator (the paper's search space).

Both have a vector version that simulates all sub-environments in one batched backend call:
``gymnasium.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point")``.
Observation, reward and info: :mod:`throwing.envs.throw`. Without importing this package first,
``gymnasium.make("throwing.envs:throwing/Throw-v0")`` imports it.
"""

from gymnasium.envs.registration import register, registry

from .throw import OBS_BOXES, OBS_FIELDS, TERM_NAMES, ThrowEnv, ThrowVectorEnv, decode_observation, encode  # noqa: F401

ENV_IDS = ("throwing/Throw-v0", "throwing/ThrowLatent-v0")

# ThrowLatent-v0 runs a trained generator, so it lives above the core (search.latent_env); Gymnasium
# imports its module only when the environment is made.
for _id, _module, _cls in ((ENV_IDS[0], "throwing.envs.throw", "Throw"), (ENV_IDS[1], "search.latent_env", "ThrowLatent")):
    if _id not in registry:
        register(id=_id, entry_point=f"{_module}:{_cls}Env", vector_entry_point=f"{_module}:{_cls}VectorEnv",
                 nondeterministic=False)

__all__ = ["ENV_IDS", "OBS_BOXES", "OBS_FIELDS", "TERM_NAMES", "ThrowEnv", "ThrowVectorEnv", "decode_observation", "encode"]
