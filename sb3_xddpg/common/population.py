"""A population of SB3 actors as one ``(population_size, n_params)`` tensor (SB3's flat layout), and its forward pass."""

import copy
import logging
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.td3.policies import Actor
from torch import nn

logger = logging.getLogger(__name__)

# Parameter-free modules that act elementwise: applying them to a (population, batch, features) tensor is the
# same as applying them to each individual's (batch, features) tensor.
ELEMENTWISE_MODULES = (
    nn.ReLU,
    nn.Tanh,
    nn.LeakyReLU,
    nn.ELU,
    nn.SELU,
    nn.SiLU,
    nn.GELU,
    nn.Sigmoid,
    nn.Softplus,
    nn.Identity,
)


def actor_to_vector(actor: nn.Module) -> th.Tensor:
    """
    :param actor: An actor network
    :return: Its parameters flattened in ``actor.parameters()`` order, as a float32 CPU tensor
    """
    return th.nn.utils.parameters_to_vector(actor.parameters()).detach().to("cpu", th.float32).clone()


def vector_to_actor(vector: th.Tensor, actor: nn.Module) -> None:
    """
    Copy ``vector`` into ``actor``'s parameters, in place (unlike PyTorch's ``vector_to_parameters``, no views of it).

    :param vector: Parameters in ``actor.parameters()`` order
    :param actor: The actor to overwrite
    :raises ValueError: if ``vector`` does not hold one value per parameter of ``actor``
    """
    parameters = list(actor.parameters())
    n_params = sum(p.numel() for p in parameters)
    if vector.numel() != n_params:
        raise ValueError(f"the vector holds {vector.numel()} values, the actor has {n_params} parameters")
    flat = vector.detach().reshape(-1)
    offset = 0
    with th.no_grad():
        for parameter in parameters:
            parameter.copy_(flat[offset : offset + parameter.numel()].view_as(parameter))
            offset += parameter.numel()


def initial_population(template: Actor, population_size: int) -> th.Tensor:
    """
    Individuals initialised the way SB3 initialises a fresh actor of the template's architecture.

    :param template: Actor whose architecture the individuals share (its weights are not used)
    :param population_size: Number of individuals
    :return: Float32 tensor of shape ``(population_size, n_params)``
    """
    rows = []
    for _ in range(population_size):
        actor = copy.deepcopy(template)
        for module in actor.modules():
            reset = getattr(module, "reset_parameters", None)
            if module is not actor and callable(reset):
                reset()
        rows.append(actor_to_vector(actor))
    return th.stack(rows)


# Architectures whose fallback to one-at-a-time evaluation was announced (once per process).
_ANNOUNCED: set[str] = set()


class StackedActor:
    """
    Forward pass of many actors of one architecture at once (an MlpPolicy's stacked; others in turn, said once).

    :param template: Actor whose architecture every individual has; it is copied to the CPU, never modified
    """

    def __init__(self, template: Actor) -> None:
        self.actor = copy.deepcopy(template).to("cpu").eval()
        self.n_params = sum(p.numel() for p in self.actor.parameters())
        self.layers = self._linear_layout()
        self.stackable = self.layers is not None
        if not self.stackable and self.describe() not in _ANNOUNCED:
            _ANNOUNCED.add(self.describe())
            logger.warning(
                "StackedActor: actors with %s cannot be stacked; the population is evaluated one individual at a time "
                "(slower, same results).",
                self.describe(),
            )

    def describe(self) -> str:
        """:return: The actor's architecture in a few words: its features extractor, layers and observation space"""
        actor = self.actor
        layers = "/".join(type(module).__name__ for module in getattr(actor.mu, "children", lambda: [])())
        return f"{type(actor.features_extractor).__name__}, {layers or type(actor.mu).__name__}, {actor.observation_space}"

    def _linear_layout(self) -> list[nn.Module | tuple[int, int, int, int]] | None:
        """:return: Each module of ``actor.mu``, a Linear's ``(weight_offset, out, in, bias_offset)``; None: unstackable"""
        actor = self.actor
        if not isinstance(actor.features_extractor, FlattenExtractor) or not isinstance(actor.mu, nn.Sequential):
            return None
        if not isinstance(actor.observation_space, spaces.Box):
            return None  # SB3's preprocessing of other spaces (one-hot encodings, dicts) is not elementwise
        ordered = list(actor.parameters())
        layout: list = []
        position, offset = 0, 0
        for module in actor.mu:
            if isinstance(module, nn.Linear) and module.bias is not None:
                # The flat layout must be exactly weight then bias, in actor.parameters() order.
                if (
                    position + 1 >= len(ordered)
                    or ordered[position] is not module.weight
                    or ordered[position + 1] is not module.bias
                ):
                    return None
                n_out, n_in = module.weight.shape
                layout.append((offset, n_out, n_in, offset + n_out * n_in))
                offset += n_out * n_in + n_out
                position += 2
            elif isinstance(module, ELEMENTWISE_MODULES):
                layout.append(module)
            else:
                return None
        if position != len(ordered):
            return None
        return layout

    def block_ids(self) -> th.Tensor:
        """
        :return: For each parameter, the neuron it feeds (neuron-level crossover's block); one each when unstackable
        """
        if self.layers is None:
            return th.arange(self.n_params)
        ids = []
        first_block = 0
        for entry in self.layers:
            if isinstance(entry, tuple):
                _, n_out, n_in, _ = entry
                neurons = th.arange(first_block, first_block + n_out)
                ids.append(neurons.repeat_interleave(n_in))
                ids.append(neurons)
                first_block += n_out
        return th.cat(ids)

    def stack(self, population: th.Tensor) -> list:
        """
        Split the population into per-layer stacked weights; do it once per evaluation, not per step.

        :param population: ``(population_size, n_params)``
        :return: The argument to pass to :meth:`forward`
        """
        population = population.detach().to("cpu", th.float32)
        if self.layers is None:
            return [population]
        n = len(population)
        stacked: list = []
        for entry in self.layers:
            if isinstance(entry, tuple):
                w_off, n_out, n_in, b_off = entry
                weight_t = population[:, w_off:b_off].reshape(n, n_out, n_in).transpose(1, 2).contiguous()
                bias = population[:, b_off : b_off + n_out].reshape(n, 1, n_out).contiguous()
                stacked.append((weight_t, bias))
            else:
                stacked.append(entry)
        return stacked

    def select(self, stacked: list, rows: np.ndarray) -> list:
        """
        Keep some individuals of a stack: a copy of their stacked weights, cheaper than :meth:`stack`.

        :param stacked: Result of :meth:`stack` (or of this method)
        :param rows: Positions, in ``stacked``, of the individuals to keep
        :return: The argument to pass to :meth:`forward` for those individuals, in that order
        """
        index = th.as_tensor(rows, dtype=th.long)
        if not self.stackable:
            return [stacked[0].index_select(0, index)]
        return [tuple(t.index_select(0, index) for t in entry) if isinstance(entry, tuple) else entry for entry in stacked]

    @th.no_grad()
    def forward(self, stacked: list, observations: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """
        Actions of every individual, in [-1, 1] (the actor's squashed output).

        :param stacked: Result of :meth:`stack`
        :param observations: Normalized observations, ``(population_size, batch, *obs_shape)`` (a dict for a Dict space)
        :return: Float32 array of shape ``(population_size, batch, action_dim)``
        """
        if isinstance(observations, dict):
            n, batch = next(iter(observations.values())).shape[:2]
        else:
            n, batch = observations.shape[:2]
        if not self.stackable:
            population = stacked[0]
            out = []
            for i in range(n):
                vector_to_actor(population[i], self.actor)
                if isinstance(observations, dict):
                    out.append(self.actor({key: th.as_tensor(value[i]) for key, value in observations.items()}))
                else:
                    out.append(self.actor(th.as_tensor(observations[i])))
            return th.stack(out).numpy()
        assert isinstance(observations, np.ndarray)
        flat = th.as_tensor(observations).reshape(n, batch, -1)
        # SB3's preprocessing of a Box (a cast, and images scaled to [0, 1]) is elementwise: apply it to the stack.
        preprocessed = preprocess_obs(flat, self.actor.observation_space, self.actor.normalize_images)
        assert isinstance(preprocessed, th.Tensor)  # a Box: one tensor
        x = preprocessed.float()
        for entry in stacked:
            if isinstance(entry, tuple):
                weight_t, bias = entry
                x = th.baddbmm(bias, x, weight_t)
            else:
                x = entry.forward(x)  # a private copy without hooks: skip nn.Module.__call__'s overhead
        return x.numpy()


#: The largest magnitude a parameter set through ``model.population`` may have: the square root of float32's largest
#: value, above which the product of two parameters (a layer's weight times the previous layer's) overflows to inf.
MAX_PARAMETER = float(np.sqrt(np.finfo(np.float32).max))


def check_population(population: Any, shape: tuple[int, ...]) -> None:
    """
    :param population: What ``model.population`` is set to
    :param shape: The population's shape, ``(population_size, n_params)``
    :raises ValueError: naming ``population``, unless it is a dense float32 tensor of ``shape`` with values (not
        ``meta``), all finite and of magnitude below :data:`MAX_PARAMETER` (else a row acts NaN)
    """
    if (
        not isinstance(population, th.Tensor)
        or tuple(population.shape) != shape
        or population.dtype != th.float32
        or population.is_meta
        or population.layout != th.strided
    ):
        kind = type(population).__name__
        if isinstance(population, th.Tensor):
            layout = "" if population.layout == th.strided else f"{str(population.layout).split('.')[-1]} "
            kind = f"{'meta ' if population.is_meta else ''}{layout}tensor of dtype {population.dtype}"
        raise ValueError(
            f"population must be a float32 tensor of shape {shape} (population_size, n_params), dense and holding "
            f"values (not a meta tensor), got a {kind} of shape {tuple(getattr(population, 'shape', ()))}"
        )
    values = population.detach()
    bad = (~th.isfinite(values) | (values.abs() >= MAX_PARAMETER)).any(dim=1)
    if bad.any():
        rows = th.nonzero(bad).flatten().tolist()
        raise ValueError(
            f"population must hold finite parameters of magnitude below {MAX_PARAMETER:.3g} (above it a layer's "
            f"product overflows float32), got NaN, infinite or larger values in rows {rows}: such a row would act NaN"
        )
