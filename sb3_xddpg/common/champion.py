"""The champion of a GA or X-DDPG (``model.champion_state``): the record of the individual the model deploys."""

import numpy as np
import torch as th

from sb3_xddpg.common.genetic import rank_fitness

#: The rows the champion plays in a trial after its challengers, in this order (:meth:`Champion.trial_rows`): its trial,
#: which decides whether it stays, and its estimate, which decides nothing (the one place this layout is written).
CHAMPION_TRIAL_ROWS = ("trial", "estimate")


def champion_plays(crowned: bool) -> int:
    """:param crowned: Whether a champion is crowned
    :return: The held-out rows a challenge plays beside its challengers: its :data:`CHAMPION_TRIAL_ROWS` and one more
    """
    return (len(CHAMPION_TRIAL_ROWS) if crowned else 0) + 1


class Champion:
    """
    The champion, ``model.champion_state``: ``fitness`` is the mean of ``returns``, its held-out episodes since crowned.

    :param params: The flat parameters it holds until it is crowned (a row of the initial population)
    """

    def __init__(self, params: th.Tensor) -> None:
        self.params = params.clone()
        self.fitness = th.tensor(-th.inf, dtype=th.float64)
        self.returns = th.zeros(0, dtype=th.float64)
        self.trial_returns = th.zeros(0, dtype=th.float64)
        # A tensor, so that SB3's save and load keep it with the others (see SAVED_TENSORS); read it as generation.
        self._generation = th.tensor(-1, dtype=th.int64)
        self._held_out = th.tensor(True)  # a tensor for the same reason; a file saved before it loads as True

    @property
    def generation(self) -> int:
        """The generation it was crowned in, -1 before any."""
        return int(self._generation)

    def restore_generation(self, generation: int) -> None:
        """:param generation: The generation it was crowned in, as a file saved before it was a tensor holds it"""
        self._generation = th.tensor(generation, dtype=th.int64)

    @property
    def held_out(self) -> bool:
        """Whether ``returns``, and so ``fitness``, are of held-out episodes (unbiased by selection)."""
        return bool(self._held_out)

    @property
    def crowned(self) -> bool:
        """Whether a champion has been crowned (before, ``params`` is an untested row and ``model.champion`` refuses)."""
        return self.generation >= 0

    def crown(self, params: th.Tensor, returns: th.Tensor, generation: int, *, held_out: bool) -> None:
        """
        :param params: Its flat parameters
        :param returns: The returns its fitness is the mean of
        :param generation: The model's generation count when it is crowned
        :param held_out: Whether ``returns`` are of held-out episodes (False: its selection returns)
        """
        self.params = params.clone()
        self.returns = returns.clone()
        self.trial_returns = th.zeros(0, dtype=th.float64)
        self.fitness = rank_fitness(returns.mean())
        self._generation = th.tensor(generation, dtype=th.int64)
        self._held_out = th.tensor(held_out)

    def beats(self, params: th.Tensor, fitness: th.Tensor) -> bool:
        """
        :param params: Flat parameters of an individual that was not selected (the injected actor)
        :param fitness: Its ranking fitness in one generation (:func:`~sb3_xddpg.common.genetic.rank_fitness`)
        :return: Whether the champion, another individual crowned on held-out episodes, has a higher ``fitness``
        """
        return self.crowned and self.held_out and not th.equal(self.params, params) and bool(self.fitness > fitness)

    def crown_if_fitter(self, params: th.Tensor, returns: th.Tensor, fitness: th.Tensor, generation: int) -> bool:
        """
        The best-in-history rule (``champion_eval_episodes=0``): crown ``params`` if its fitness beats the champion's.

        :param params: Flat parameters of the generation's fittest individual
        :param returns: Its selection returns
        :param fitness: Its ranking fitness
        :param generation: The model's generation count
        """
        if fitness > self.fitness:
            self.crown(params, returns, generation, held_out=False)
            return True
        return False

    def trial_rows(self, challengers: th.Tensor) -> th.Tensor:
        """
        :param challengers: Flat parameters of the challengers, ``(n, n_params)``
        :return: A trial's rows: the challengers, then the champion's :data:`CHAMPION_TRIAL_ROWS` if it is crowned
        """
        rows = list(challengers)
        if self.crowned:
            rows += [self.params] * len(CHAMPION_TRIAL_ROWS)
        return th.stack(rows)

    def challenge(self, n_challengers: int, returns: np.ndarray, fitness: np.ndarray) -> int | None:
        """
        Settle a trial of :meth:`trial_rows`: the champion's rows join ``trial_returns`` and ``returns``.

        :param n_challengers: The challengers the trial rows began with
        :param returns: The trial's returns, one row per trial row
        :param fitness: The trial's mean return of each row
        :return: The best challenger whose trial mean beats the champion's pooled one (uncrowned: any finite one), or None
        """
        bar = th.tensor(-th.inf, dtype=th.float64)
        if self.crowned:
            trial, estimate = returns[n_challengers : n_challengers + len(CHAMPION_TRIAL_ROWS)]
            self.trial_returns = th.cat([self.trial_returns, th.as_tensor(trial, dtype=th.float64)])
            bar = rank_fitness(self.trial_returns.mean())
            # The estimate episodes decide nothing: pooled, they keep fitness unbiased and make it less noisy.
            self.returns = th.cat([self.returns, th.as_tensor(estimate, dtype=th.float64)])
            self.fitness = rank_fitness(self.returns.mean())
        means = rank_fitness(th.as_tensor(fitness[:n_challengers], dtype=th.float64))
        best = int(th.argmax(means))
        if th.isfinite(means[best]) and means[best] > bar:
            return best
        return None


#: The champion's tensors as SB3 saves them (``_get_torch_save_params``), dotted paths from the model.
SAVED_TENSORS = [
    "champion_state.params",
    "champion_state.fitness",
    "champion_state.returns",
    "champion_state.trial_returns",
    "champion_state._generation",
    "champion_state._held_out",
]
