# GA alone (no gradients, the paper's Section 3 baseline) for rl-baselines3-zoo: `xddpg train --algo ga --env <id>`.
# GA settings: the package defaults, chosen by benchmarks/ga_search.py on Swimmer-v5 and LunarLanderContinuous-v3
# at 300k steps and confirmed on Swimmer at 1M (docs/results.md, "Tuning the GA": one fitness episode, mutation
# sigma 0.3 and a champion rule held to 10% of the steps), written out so that they can be edited; individuals
# have DDPG's actor architecture ([400, 300], the policy's default). n_timesteps (every step of the population's evaluations)
# is the budget of the zoo's ARS entry for the same env (rl_zoo3 2.9.2 hyperparams/ars.yml; its -v4 entries for
# the MuJoCo -v5 envs), the zoo's closest gradient-free algorithm. The GA needs a single env (n_envs 1): it only
# reads the env's spaces and rebuilds the env from its spec for the evaluations. Through the zoo, --eval-freq
# and --save-freq count environment steps (the zoo's `ga` wraps its callbacks, see sb3_xddpg.zoo.ZooGA).

# Envs not listed: package defaults, with the zoo's ARS default budget (measured on Swimmer and LunarLander only)
default: &default
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 1
  population_size: 10
  n_eval_episodes: 1
  elite_fraction: 0.2
  tournament_size: 3
  crossover_prob: 0.5
  mutation_sigma: 0.3
  mutation_rate: 0.1
  champion_budget: 0.1

# defaults (not measured on this env); budget: zoo ARS Pendulum-v1
Pendulum-v1:
  <<: *default
  n_timesteps: !!float 2e6

# defaults (the search: champion 138.1 +- 37.8, 3 seeds at 300k); budget: zoo ARS LunarLanderContinuous-v3
LunarLanderContinuous-v3:
  <<: *default
  n_timesteps: !!float 2e6

# defaults (the search: champion 156.9 +- 9.9, 4 seeds at 300k); budget: zoo ARS Swimmer-v4
Swimmer-v5:
  <<: *default
  n_timesteps: !!float 2e6

# defaults (not measured on this env); budget: zoo ARS HalfCheetah-v4
HalfCheetah-v5:
  <<: *default
  n_timesteps: !!float 1.25e7

# defaults (not measured on this env); budget: zoo ARS Hopper-v4
Hopper-v5:
  <<: *default
  n_timesteps: !!float 7e6
