# AE-DDPG (distributed explorers + episodic memory) for rl-baselines3-zoo: `xddpg train --algo aeddpg --env <id>`.
# DDPG part of each entry: the zoo's tuned DDPG values (rl_zoo3 2.9.2 hyperparams/ddpg.yml, same env; its -v4
# entries for the MuJoCo -v5 envs), except two settings of ours (untuned): n_envs is the number of explorers (4,
# as in the README example), and gradient_steps -1 takes one gradient step per transition collected, which keeps
# the zoo DDPG's update-to-data ratio (train_freq 1, gradient_steps 1, one env) with 4 explorers.
# Episodic memory settings: the package defaults (untuned).
# action_noise (noise_type / noise_std) is the explorers' base noise, scaled from 0.5 to 2 across explorers.

# Envs not listed: the zoo's DDPG 'default' entry, our n_envs / gradient_steps, package defaults
default: &default
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 4
  train_freq: 1
  gradient_steps: -1
  noise_type: 'normal'
  noise_std: 0.1
  # episodic memory settings: package defaults (untuned)
  episodic_buffer_size: 100000
  episodic_fraction: 0.1
  episodic_return_quantile: 0.8

# DDPG part: zoo defaults (rl_zoo3 ddpg.yml Pendulum-v1); the rest: see the top of this file
Pendulum-v1:
  <<: *default
  n_timesteps: 20000
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[400, 300])"

# DDPG part: zoo defaults (rl_zoo3 ddpg.yml LunarLanderContinuous-v3); the rest: see the top of this file
LunarLanderContinuous-v3:
  <<: *default
  n_timesteps: !!float 3e5
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[400, 300])"

# DDPG part: zoo defaults (rl_zoo3 ddpg.yml HalfCheetah-v4 (mujoco-defaults)); the rest: see the top of this file
HalfCheetah-v5: &mujoco
  <<: *default
  n_timesteps: !!float 1e6
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  learning_rate: !!float 1e-3
  batch_size: 256
  policy_kwargs: "dict(net_arch=[400, 300])"

# DDPG part: zoo defaults (rl_zoo3 ddpg.yml Hopper-v4 (mujoco-defaults)); the rest: see the top of this file
Hopper-v5:
  <<: *mujoco

# DDPG part: zoo defaults (rl_zoo3 ddpg.yml Swimmer-v4 (mujoco-defaults with gamma 0.9999)); the rest: see the top of this file
Swimmer-v5:
  <<: *mujoco
  gamma: 0.9999
