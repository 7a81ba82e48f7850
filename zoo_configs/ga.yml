# GA alone (no gradients, the paper's Section 3 baseline) for rl-baselines3-zoo: `xddpg train --algo ga --env <id>`.
# GA settings: the package defaults (untuned), written out so that they can be edited; individuals have DDPG's
# actor architecture ([400, 300], the policy's default). n_timesteps (every step of the population's evaluations)
# is the budget of the zoo's ARS entry for the same env (rl_zoo3 2.9.2 hyperparams/ars.yml; its -v4 entries for
# the MuJoCo -v5 envs), the zoo's closest gradient-free algorithm. The GA needs a single env (n_envs 1): it only
# reads the env's spaces and rebuilds the env from its spec for the evaluations. Through the zoo, --eval-freq
# and --save-freq count environment steps (the zoo's `ga` wraps its callbacks, see sb3_xddpg.zoo.ZooGA).

# Envs not listed: package defaults, with the zoo's ARS default budget
default: &default
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 1
  population_size: 10
  n_eval_episodes: 5
  elite_fraction: 0.2
  tournament_size: 3
  crossover_prob: 0.5
  mutation_sigma: 0.02
  mutation_rate: 0.1

# defaults (untuned); budget: zoo ARS Pendulum-v1
Pendulum-v1:
  <<: *default
  n_timesteps: !!float 2e6

# defaults (untuned); budget: zoo ARS LunarLanderContinuous-v3
LunarLanderContinuous-v3:
  <<: *default
  n_timesteps: !!float 2e6

# defaults (untuned); budget: zoo ARS Swimmer-v4
Swimmer-v5:
  <<: *default
  n_timesteps: !!float 2e6

# defaults (untuned); budget: zoo ARS HalfCheetah-v4
HalfCheetah-v5:
  <<: *default
  n_timesteps: !!float 1.25e7

# defaults (untuned); budget: zoo ARS Hopper-v4
Hopper-v5:
  <<: *default
  n_timesteps: !!float 7e6
