"""Optional, lazy ``torch.compile`` with one process-wide switch.

Used for the KAN kernels and, on request, for a policy's whole sampling denoiser.

Compilation happens on the first call that would use it (never at import or construction), only
for float32/float16/bfloat16 inputs (float64 is for checks and always runs eagerly) outside
``torch.func`` transforms (inside ``vmap``/``grad`` the eager function runs), and can be
switched off with :func:`set_compile_enabled` or the environment variable
``KAN_POLICY_COMPILE=0``. If the compiler backend fails (e.g. no C++ compiler), the function
warns once and stays eager.

Parameter shapes are static under dynamo, so every distinct layer shape is one more cache entry of
the same code object; the first compilation therefore raises dynamo's per-function recompile limit
to at least ``recompile_limit`` (default 64) so that a network with many KAN layers does not fall
back to eager after 8 of them.
"""

import os
import warnings
from collections.abc import Callable
from typing import Any

import torch

_COMPILE_ENABLED = os.environ.get("KAN_POLICY_COMPILE", "1") != "0"
_COMPILED_DTYPES = (torch.float32, torch.float16, torch.bfloat16)


def set_compile_enabled(enabled: bool) -> bool:
    """Switch lazy compilation of the KAN kernels on or off for the whole process.

    Args:
        enabled: ``True`` to compile on first use, ``False`` to always run eagerly.

    Returns:
        The previous setting, so callers can restore it.
    """
    global _COMPILE_ENABLED
    if not isinstance(enabled, bool):
        raise TypeError(f"enabled must be a bool, got {type(enabled).__name__}")
    previous = _COMPILE_ENABLED
    _COMPILE_ENABLED = enabled
    return previous


def compile_enabled() -> bool:
    """Whether lazy compilation is currently switched on."""
    return _COMPILE_ENABLED


class LazyCompiled:
    """A function that runs eagerly or through ``torch.compile``, built on first use.

    Args:
        fn: The eager function; its first positional argument decides (by dtype) whether the
            compiled version is used.
        recompile_limit: Lower bound applied to ``torch._dynamo.config.recompile_limit`` when
            compiling.
        **compile_kwargs: Passed to ``torch.compile``.
    """

    def __init__(
        self, fn: Callable[..., Any], *, recompile_limit: int = 64, **compile_kwargs: Any
    ) -> None:
        self.eager = fn
        self._recompile_limit = recompile_limit
        self._compile_kwargs = compile_kwargs
        self._compiled: Callable[..., Any] | None = None
        self._failed = False

    def __getstate__(self) -> dict[str, Any]:
        # The compiled function wraps the original ``fn``: a copy (deepcopy, pickle) must compile
        # its own ``fn`` (e.g. the copied module's bound ``forward``), never reuse this one.
        return {**self.__dict__, "_compiled": None, "_failed": False}

    def uses_compiled(self, x: torch.Tensor) -> bool:
        """Whether a call with first argument ``x`` goes through the compiled function."""
        return (
            _COMPILE_ENABLED
            and not self._failed
            and x.dtype in _COMPILED_DTYPES
            and not torch.compiler.is_compiling()
            # Under torch.func transforms (vmap, grad, ...) inputs are wrapped tensors that the
            # compiled graph was not traced for; the eager ops compose with every transform.
            and not torch._C._are_functorch_transforms_active()
        )

    def __call__(self, x: torch.Tensor, *args: Any) -> Any:
        """Call the compiled function if :meth:`uses_compiled` allows it, else the eager one."""
        if not self.uses_compiled(x):
            return self.eager(x, *args)
        if self._compiled is None:
            config = torch._dynamo.config
            config.recompile_limit = max(config.recompile_limit, self._recompile_limit)
            self._compiled = torch.compile(self.eager, **self._compile_kwargs)
        try:
            return self._compiled(x, *args)
        except Exception as error:  # a backend failure must not break a working eager model
            self._failed = True
            warnings.warn(
                f"torch.compile failed for {self.eager.__name__} ({error!r}); running eagerly.",
                RuntimeWarning,
                stacklevel=2,
            )
            return self.eager(x, *args)
