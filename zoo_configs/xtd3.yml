# X-TD3 (GA + AE-TD3) for rl-baselines3-zoo: `xddpg train --algo xtd3 --env <id>`.
# TD3 part of each entry: the zoo's tuned TD3 values (rl_zoo3 2.9.2 hyperparams/td3.yml, same env; its -v4
# entries for the MuJoCo -v5 envs), except two settings of ours (untuned): n_envs is the number of explorers (4,
# as in the README example), and gradient_steps -1 takes one gradient step per transition collected, which keeps
# the zoo TD3's update-to-data ratio (train_freq 1, gradient_steps 1, one env) with 4 explorers. TD3's own
# settings (policy_delay 2, target_policy_noise 0.2, target_noise_clip 0.5, n_critics 2) are TD3's defaults, as
# in the zoo, which does not set them.
# GA settings: the package defaults, chosen by benchmarks/ga_search.py (docs/results.md, "Tuning the GA");
# generation and memory settings: the package defaults (not tuned yet), written out so that they can be edited, but
# for n_champion_candidates, champion_eval_episodes, common_random_numbers, generation_freq_bounds,
# ga_share_bounds and genetic_updates_per_step, which are left to the package defaults (as are the evaluator's settings); add them here
# to change them. n_timesteps counts every environment step, explorers' and GA evaluations' (docs/guide/budget.md,
# "Counting environment steps"), so the zoo's TD3 budget leaves the explorers fewer steps than TD3 gets;
# learning_starts counts both.
# action_noise (noise_type / noise_std) is the explorers' base noise, scaled from 0.5 to 2 across explorers.

# Envs not listed: the zoo's TD3 'default' entry, our n_envs / gradient_steps, package defaults
default: &default
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 4
  train_freq: 1
  gradient_steps: -1
  noise_type: 'normal'
  noise_std: 0.1
  # GA settings: package defaults (tuned on the GA alone); generation and memory settings: package defaults
  population_size: 10
  n_eval_episodes: 1
  elite_fraction: 0.2
  tournament_size: 3
  crossover_prob: 0.5
  mutation_sigma: 0.3
  mutation_rate: 0.1
  champion_budget: 0.1
  generation_freq: 5000
  genetic_fraction: 0.3
  guided_fraction: 0.5
  guided_steps: 100
  guided_steps_per_step: 0.0
  guided_learning_rate: !!float 1e-3
  guided_patience: 3
  elite_pull: 0.1
  pull_target: duel
  pull_margin: 0.0
  copy_margin: null
  prescreen_candidates: 1
  fitness_horizon: null
  episodic_buffer_size: 100000
  episodic_fraction: 0.1
  episodic_return_quantile: 0.8

# TD3 part: zoo defaults (rl_zoo3 td3.yml Pendulum-v1); the rest: see the top of this file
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

# TD3 part: zoo defaults (rl_zoo3 td3.yml LunarLanderContinuous-v3); the rest: see the top of this file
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

# TD3 part: zoo defaults (rl_zoo3 td3.yml HalfCheetah-v4 (mujoco-defaults)); the rest: see the top of this file
HalfCheetah-v5: &mujoco
  <<: *default
  n_timesteps: !!float 1e6
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  learning_rate: !!float 1e-3
  batch_size: 256
  policy_kwargs: "dict(net_arch=[400, 300])"

# TD3 part: zoo defaults (rl_zoo3 td3.yml Hopper-v4 (mujoco-defaults)); the rest: see the top of this file
Hopper-v5:
  <<: *mujoco

# TD3 part: zoo defaults (rl_zoo3 td3.yml Swimmer-v4 (mujoco-defaults with gamma 0.9999)); the rest: see the top of this file
Swimmer-v5:
  <<: *mujoco
  gamma: 0.9999
