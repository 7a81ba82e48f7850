# TD3 baseline for rl-baselines3-zoo: `xddpg train --algo td3 --env <id>` (plain SB3 TD3).
# Every value is the zoo's tuned TD3 entry from rl_zoo3 2.9.2 hyperparams/td3.yml, unchanged. The zoo has no
# MuJoCo -v5 entries: Swimmer-v5, HalfCheetah-v5 and Hopper-v5 take its -v4 values (mujoco-defaults; Swimmer
# with the zoo's gamma 0.9999).
# An env not listed here takes rl_zoo3's own td3.yml (xddpg train --algo td3 falls back to it).

# zoo defaults: rl_zoo3 td3.yml Pendulum-v1
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  gradient_steps: 1
  train_freq: 1
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[400, 300])"

# zoo defaults: rl_zoo3 td3.yml LunarLanderContinuous-v3
LunarLanderContinuous-v3:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  gradient_steps: 1
  train_freq: 1
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[400, 300])"

# zoo defaults: rl_zoo3 td3.yml HalfCheetah-v4 (mujoco-defaults)
HalfCheetah-v5: &mujoco-defaults
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  learning_rate: !!float 1e-3
  batch_size: 256
  policy_kwargs: "dict(net_arch=[400, 300])"

# zoo defaults: rl_zoo3 td3.yml Hopper-v4 (mujoco-defaults)
Hopper-v5:
  <<: *mujoco-defaults

# zoo defaults: rl_zoo3 td3.yml Swimmer-v4 (mujoco-defaults with gamma 0.9999)
Swimmer-v5:
  <<: *mujoco-defaults
  gamma: 0.9999
