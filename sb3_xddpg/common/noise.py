"""Action noises for AE-DDPG's explorers."""

import copy
from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.noise import ActionNoise, VectorizedActionNoise


class RandomWalkActionNoise(ActionNoise):
    """
    AE-DDPG's random-walk action noise: Gaussian steps from ``mean`` (again at each ``reset``) within ``mean +- bound``.

    :param mean: Starting point of the walk, in the action space's shape
    :param sigma: Standard deviation of each step's increment, same shape (>= 0)
    :param bound: Half-width of the interval the walk stays in (> 0); ``np.inf`` for an unconfined walk
    :param dtype: Type of the output noise
    """

    def __init__(
        self, mean: np.ndarray, sigma: np.ndarray, bound: float = 0.3, dtype: np.typing.DTypeLike = np.float32
    ) -> None:
        self._mu = np.asarray(mean, dtype=np.float64)
        self._sigma = np.asarray(sigma, dtype=np.float64)
        if np.any(self._sigma < 0):
            raise ValueError(f"sigma must be >= 0, got {sigma}")
        if not bound > 0:
            raise ValueError(f"bound must be > 0, got {bound}")
        self._bound = bound
        self._dtype = dtype
        self._noise = self._mu.copy()
        super().__init__()
        self.reset()

    def __call__(self) -> np.ndarray:
        step = np.random.normal(0.0, 1.0, size=self._mu.shape) * self._sigma
        self._noise = np.clip(self._noise + step, self._mu - self._bound, self._mu + self._bound)
        return self._noise.astype(self._dtype)

    def reset(self) -> None:
        self._noise = self._mu.copy()

    def __repr__(self) -> str:
        return f"RandomWalkActionNoise(mu={self._mu}, sigma={self._sigma}, bound={self._bound})"


class ScaledActionNoise(ActionNoise):
    """
    Another noise multiplied by a constant: how each explorer gets its own noise scale.

    :param base_noise: The noise to scale
    :param scale: Multiplier (>= 0)
    """

    def __init__(self, base_noise: ActionNoise, scale: float) -> None:
        if scale < 0:
            raise ValueError(f"scale must be >= 0, got {scale}")
        super().__init__()
        self.base_noise = base_noise
        self.scale = float(scale)

    def __call__(self) -> np.ndarray:
        return self.scale * self.base_noise()

    def reset(self) -> None:
        self.base_noise.reset()

    def __repr__(self) -> str:
        return f"ScaledActionNoise({self.base_noise!r}, scale={self.scale})"


def default_explorer_noise_scales(n_explorers: int) -> list[float]:
    """
    :param n_explorers: Number of explorers
    :return: One noise scale per explorer, from 0.5 to 2 geometrically (1 for a single explorer)
    """
    if n_explorers == 1:
        return [1.0]
    return [float(s) for s in np.geomspace(0.5, 2.0, n_explorers)]


class ExplorerActionNoise(VectorizedActionNoise):
    """
    One independent copy of ``base_noise`` per explorer, explorer ``i``'s multiplied by ``scales[i]``.

    :param base_noise: Noise each explorer gets a copy of
    :param scales: Multiplier of each explorer's noise (>= 0), one per explorer
    """

    def __init__(self, base_noise: ActionNoise, scales: Sequence[float]) -> None:
        super().__init__(ScaledActionNoise(base_noise, 1.0), len(scales))
        self.scales = [float(s) for s in scales]
        self.noises = [ScaledActionNoise(copy.deepcopy(base_noise), scale) for scale in self.scales]

    @property
    def unscaled_noise(self) -> ActionNoise:
        """The noise each explorer has a scaled copy of."""
        assert isinstance(self.base_noise, ScaledActionNoise)
        return self.base_noise.base_noise

    def __repr__(self) -> str:
        return f"ExplorerActionNoise({self.unscaled_noise!r}, scales={self.scales})"
