"""
Save a tiny GA and XDDPG, with what they predict, for ``tests/test_save_load.py``'s test that zips of earlier
versions still load. Run it with the version to record on the path:

    PYTHONPATH=<checkout of that version> python tests/data/make_fixture.py tests/data
"""

import json
import sys

import numpy as np
import torch as th

from sb3_xddpg import GA, XDDPG
from sb3_xddpg.version import __version__


def main(out: str) -> None:
    th.set_num_threads(1)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(5, 3)).astype(np.float32)
    common = dict(
        seed=0,
        evaluator="in_process",
        population_size=4,
        n_eval_episodes=1,
        n_champion_candidates=1,
        champion_eval_episodes=1,
    )
    models = {
        "GA": (GA("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8, 8]), **common), 3_000),
        "XDDPG": (
            XDDPG(
                "MlpPolicy",
                "Pendulum-v1",
                learning_starts=50,
                buffer_size=5_000,
                batch_size=32,
                episodic_buffer_size=2_000,
                generation_freq=200,
                policy_kwargs=dict(net_arch=[8, 8]),  # a dict of its own: DDPG adds n_critics to it
                **common,
            ),
            2_000,
        ),
    }
    for name, (model, steps) in models.items():
        model.learn(steps)
        assert model.champion_generation >= 0
        stem = f"{name.lower()}_{__version__}"
        model.save(f"{out}/{stem}.zip")
        expected = dict(
            version=__version__,
            obs=obs.tolist(),
            predict=model.predict(obs, deterministic=True)[0].tolist(),
            champion_predict=model.champion.predict(obs, deterministic=True)[0].tolist(),
            champion_params=model.champion_params.tolist(),
            champion_fitness=float(model.champion_fitness),
            champion_returns=model.champion_returns.tolist(),
            champion_trial_returns=model.champion_trial_returns.tolist(),
            champion_generation=int(model.champion_generation),
            generation=int(model.generation),
            num_timesteps=int(model.num_timesteps),
            population=model.population.tolist(),
            population_fitness=[None if np.isnan(f) else float(f) for f in model.population_fitness.tolist()],
        )
        with open(f"{out}/{stem}.json", "w") as file:
            json.dump(expected, file)
        print(stem, model.num_timesteps, model.generation, model.champion_generation, float(model.champion_fitness))


if __name__ == "__main__":
    main(sys.argv[1])
