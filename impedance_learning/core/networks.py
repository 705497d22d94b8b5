"""Multilayer perceptrons of section 4.1: linear input units, sigma_i(x) = a_i tanh(x) in hidden and
output units (eq. 9), trained by error back-propagation.

Parameters live in one flat float64 vector (``params``): layer by layer, the block [W_i | b_i] row-major,
so a network can be streamed, saved and loaded as a single array. The passes themselves are compiled
(kernels.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import CheckpointError, ConfigError, InputError
from .loading import LazyModule

kernels = LazyModule("impedance_learning.core.kernels", globals(), "kernels")  # the compiled passes, on first use


@dataclass(frozen=True)
class NetworkConfig:
    """Structure of one network.

    sizes: units per layer, e.g. (8, 20, 20, 4) for PCN/VCN (section 5).
    hidden_gain: a_i of eq. 9 for hidden units [-]. output_gain: a_i of eq. 9 for output units (the limit
    of each output, e.g. 100 for PCN/VCN, section 5.1.1). input_scale: each input is divided by this
    (length sizes[0]) so that typical inputs are O(1). init_range: initial |w| < init_range (0.01).
    """

    sizes: tuple[int, ...]
    output_gain: float
    input_scale: tuple[float, ...]
    hidden_gain: float = 1.0
    init_range: float = 0.01

    def __post_init__(self):
        if len(self.sizes) < 2 or min(self.sizes) < 1:
            raise ConfigError("sizes", f"need at least input and output layers, got {self.sizes}")
        if len(self.input_scale) != self.sizes[0]:
            raise ConfigError("input_scale", f"needs {self.sizes[0]} entries, got {len(self.input_scale)}")
        if min(self.input_scale) <= 0 or self.output_gain <= 0 or self.hidden_gain <= 0:
            raise ConfigError("gains", "input_scale, output_gain and hidden_gain must be positive")
        if not 0 < self.init_range:
            raise ConfigError("init_range", "must be positive")


def parameter_count(sizes: tuple[int, ...]) -> int:
    """Number of weights and biases of a network with these layer sizes."""
    return sum(n_out * (n_in + 1) for n_in, n_out in zip(sizes[:-1], sizes[1:]))


def initial_parameters(cfg: NetworkConfig, rng: np.random.Generator) -> np.ndarray:
    """Initial weights, uniform in (-init_range, init_range) (section 5.1.1: |w| < 0.01), one draw of
    ``rng`` per network: networks drawn in the same order from one seed get the same weights wherever
    they are built."""
    return rng.uniform(-cfg.init_range, cfg.init_range, parameter_count(cfg.sizes))


class MLP:
    """A feed-forward network y = a_L tanh(W_L ... a_1 tanh(W_1 (x / s) + b_1) ... + b_L) (eq. 9).

    Layer i is stored as one (n_out, n_in + 1) block [W_i | b_i] of ``params`` and fed its input with a
    trailing 1, so W_i a + b_i is a single product (and its gradient a single outer product).
    """

    def __init__(self, cfg: NetworkConfig, rng: np.random.Generator | None = None, params: np.ndarray | None = None):
        """Initial weights drawn from ``rng`` (:func:`initial_parameters`), or given as ``params``."""
        self.cfg = cfg
        shapes = [(n_out, n_in) for n_in, n_out in zip(cfg.sizes[:-1], cfg.sizes[1:])]
        self.n_params = sum(r * (c + 1) for r, c in shapes)
        if params is None:
            if rng is None:
                raise InputError("MLP needs an rng or its initial params")
            params = initial_parameters(cfg, rng)
        self.params = np.array(params, dtype=float)
        if self.params.shape != (self.n_params,):
            raise InputError(f"expected {self.n_params} parameters, got shape {self.params.shape}")
        self._grad = np.zeros(self.n_params)
        self._inv_scale = 1.0 / np.asarray(cfg.input_scale, dtype=float)
        # the compiled passes (kernels.py) work on flat buffers: every layer's input with its trailing 1
        # (``_inputs`` at ``_in_off[i]``) and every layer's tanh before the gain (``_tanhs`` at ``_t_off[i]``)
        self._shapes = shapes
        self._sizes = np.asarray(cfg.sizes, dtype=np.int64)
        self._gains = np.array([cfg.hidden_gain] * (len(shapes) - 1) + [cfg.output_gain], dtype=float)
        self._in_off = np.cumsum([0] + [c + 1 for _, c in shapes[:-1]], dtype=np.int64)
        self._t_off = np.cumsum([0] + [r for r, _ in shapes[:-1]], dtype=np.int64)
        self._inputs = np.zeros(sum(c + 1 for _, c in shapes))
        self._tanhs = np.zeros(sum(r for r, _ in shapes))
        widest = max(cfg.sizes)
        self._delta, self._delta_next = np.zeros(widest), np.zeros(widest)
        self._last_x: np.ndarray | None = None
        self._last_y: np.ndarray | None = None
        # a forward pass's arrays in the order kernels.mlp_forward takes them (without x), for compiled callers
        self._kernel_args = (self.params, self._inv_scale, self._sizes, self._gains, self._inputs, self._in_off,
                             self._tanhs, self._t_off)

    @property
    def n_inputs(self) -> int:
        return self.cfg.sizes[0]

    @property
    def n_outputs(self) -> int:
        return self.cfg.sizes[-1]

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Outputs for input x (unscaled, length sizes[0]) by eq. 9; caches activations for :meth:`gradient`."""
        xa = np.array(x, dtype=float)  # (a copy: C-contiguous and writable, as the kernel's signature says)
        if xa.shape != (self.cfg.sizes[0],):
            raise InputError(f"expected {self.cfg.sizes[0]} inputs, got shape {xa.shape}")
        self._last_x = x
        self._last_y = kernels.mlp_forward(self.params, xa, self._inv_scale, self._sizes, self._gains,
                                           self._inputs, self._in_off, self._tanhs, self._t_off)
        return self._last_y

    def forwarded(self, x: np.ndarray, y: np.ndarray) -> None:
        """A compiled caller ran the forward pass at x with the arrays of ``_kernel_args``: y is its output,
        the activations for :meth:`gradient` are in the buffers, as :meth:`forward` leaves them."""
        self._last_x, self._last_y = x, y

    def gradient(self, dE_dy: np.ndarray) -> np.ndarray:
        """dE/dw for all parameters, given dE/dy at the outputs of the last :meth:`forward` (back-propagation).

        Returns a view of an internal buffer (flat, same layout as ``params``); copy it to keep it.
        """
        g = np.array(dE_dy, dtype=float).ravel()
        if g.shape != (self.cfg.sizes[-1],):
            raise InputError(f"expected {self.cfg.sizes[-1]} output derivatives, got shape {g.shape}")
        kernels.mlp_backward(self.params, g, self._sizes, self._gains, self._inputs, self._in_off,
                             self._tanhs, self._t_off, self._grad, self._delta, self._delta_next)
        return self._grad

    def descend(self, dE_dy: np.ndarray, rate: float) -> None:
        """One gradient-descent step w <- w - rate * dE/dw (eqs. 15, 16, 25, 29, 50) at the last forward."""
        kernels.descend(self.params, self.gradient(dE_dy), float(rate))

    def input_jacobian(self, x: np.ndarray) -> np.ndarray:
        """dy/dx, (n_outputs, n_inputs), at input x (unscaled): eq. 9 differentiated layer by layer
        (kernels.mlp_input_jacobian, which the compiled controller step calls too). Does not touch the
        cache of :meth:`forward`."""
        xa = np.array(x, dtype=float)
        if xa.shape != (self.cfg.sizes[0],):
            raise InputError(f"expected {self.cfg.sizes[0]} inputs, got shape {xa.shape}")
        inputs, tanhs = np.empty_like(self._inputs), np.empty_like(self._tanhs)
        kernels.mlp_forward(self.params, xa, self._inv_scale, self._sizes, self._gains, inputs, self._in_off, tanhs,
                            self._t_off)
        J = np.empty((self.cfg.sizes[-1], self.cfg.sizes[0]))
        kernels.mlp_input_jacobian(self.params, self._inv_scale, self._sizes, self._gains, tanhs, self._t_off, J)
        return J

    def output_at(self, x: np.ndarray) -> np.ndarray:
        """Outputs for x: the cached ones if x is the very array last passed to :meth:`forward`."""
        if x is self._last_x:
            return self._last_y
        return self.forward(x)

    def descend_at(self, x: np.ndarray, dE_dy: np.ndarray, rate: float) -> None:
        """Gradient step for input x: re-runs :meth:`forward` unless x is the very array last passed to it."""
        if x is not self._last_x:
            self.forward(x)
        self.descend(dE_dy, rate)

    def set_params(self, flat: np.ndarray) -> None:
        """Replace all parameters in place (keeps the views valid)."""
        flat = np.asarray(flat, dtype=float)
        if flat.shape != (self.n_params,):
            raise InputError(f"expected {self.n_params} parameters, got shape {flat.shape}")
        if not np.isfinite(flat).all():
            raise InputError("parameters must be finite")
        self.params[:] = flat
        self._last_x = None  # cached activations belong to the old parameters

    def save(self, path: str | Path) -> None:
        """Write the structure and parameters to an .npz file."""
        np.savez(path, sizes=np.array(self.cfg.sizes), params=self.params)

    def load(self, path: str | Path) -> None:
        """Read parameters saved by :meth:`save`; the structure must match."""
        try:
            with np.load(path) as data:
                sizes, params = tuple(int(s) for s in data["sizes"]), data["params"]
        except (OSError, KeyError, ValueError) as exc:
            raise CheckpointError(f"cannot read network checkpoint {path}: {exc}") from exc
        if sizes != tuple(self.cfg.sizes):
            raise CheckpointError(f"checkpoint {path} has sizes {sizes}, network has {self.cfg.sizes}")
        self.set_params(params)
