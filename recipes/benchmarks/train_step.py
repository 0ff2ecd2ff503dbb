"""Training-step throughput and chunk latency of all six denoiser variants, side by side.

For each preset (``cpu``, ``paper``) every variant is built as a Push-T keypoints policy
(Do = 20, A = 2, To = 2, H = 16, Ta = 8) and measured interleaved: each round times one training
step of every variant, then one chunk of every variant, so machine load drifts hit all variants
alike. Reported numbers are medians over the timed rounds.

* Training step: chunk loss forward + backward, gradient clipping at 1.0, AdamW step and EMA
  update (what one ``Trainer`` optimisation step does), on a random ``[B, H]`` batch.
* Chunk latency: one ``DiffusionPolicy`` call at batch 1 (``--inference-steps`` DDIM steps,
  10 by default), i.e. one executed action chunk, in steady state as in a control loop: each
  round runs ``--chunk-repeats`` consecutive chunks per variant and times all but the first
  (which only refills the caches that the other variants' training steps evicted). ``chunk ms``
  as trained and evaluated by default (eager network, compiled KAN kernels), ``compiled ms``
  after ``DiffusionPolicy.compile_for_inference()`` (the whole denoiser as one graph).

The KAN kernels use the library's lazy ``torch.compile`` unless ``--no-compile`` (which also drops
the ``compiled ms`` column); compilation happens in the warm-up rounds, which are not timed.

    python recipes/benchmarks/train_step.py [--presets cpu paper] [--batch 256] [--iters 10]
        [--warmup 2] [--chunk-repeats 3] [--threads 2] [--variants kp_c dp_c ...] [--no-compile]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from tensordict import TensorDict

from kan_policy.agents.diffusion_loss import DiffusionChunkLoss
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.ema import EMAModel
from kan_policy.agents.offline_training import make_optimizer
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.modules.denoiser_factory import DENOISERS, PRESETS, count_parameters
from kan_policy.modules.lazy_compile import set_compile_enabled

OBS_DIM, ACTION_DIM = 20, 2  # KP/PushTKeypoints-v0
HORIZON, N_OBS_STEPS, N_ACTION_STEPS = 16, 2, 8
LABELS = {
    "dp_c": "DP-C",
    "kp_c": "KP-C",
    "dp_c_groupkan": "DP-C+Group-KAN",
    "dp_t": "DP-T",
    "kp_t": "KP-T",
    "dp_t_kanlinear": "DP-T+KANLinear",
}


@dataclass
class Subject:
    """One variant at one preset, with its timings (seconds)."""

    variant: str
    preset: str
    parameters: int
    train_step: Callable[[], None]
    sample_chunk: Callable[[], None]
    sample_compiled_chunk: Callable[[], None]
    step_times: list[float] = field(default_factory=list)
    chunk_times: list[float] = field(default_factory=list)
    compiled_chunk_times: list[float] = field(default_factory=list)


def make_subject(
    variant: str, preset: str, batch_size: int, inference_steps: int, seed: int = 0
) -> Subject:
    """Build a variant's policy, loss, optimizer, EMA and random batch.

    Args:
        variant: Denoiser name.
        preset: ``"cpu"`` or ``"paper"``.
        batch_size: Windows per training step.
        inference_steps: DDIM steps per chunk.
        seed: Seed of the weights and the data.

    Returns:
        The subject with its two timed closures.
    """
    torch.manual_seed(seed)
    config = DiffusionPolicyConfig(
        denoiser=variant,
        preset=preset,
        obs_dim=OBS_DIM,
        action_dim=ACTION_DIM,
        horizon=HORIZON,
        n_obs_steps=N_OBS_STEPS,
        n_action_steps=N_ACTION_STEPS,
        num_inference_steps=inference_steps,
    )
    policy = DiffusionPolicy(config)
    policy.fit_normalizer(torch.rand(1000, OBS_DIM) * 512, torch.rand(1000, ACTION_DIM) * 512)
    loss_module = DiffusionChunkLoss(policy, n_obs_steps=N_OBS_STEPS, mask_padding=False)
    optimizer = make_optimizer(policy, lr=1e-4, betas=(0.95, 0.999), weight_decay=1e-6)
    ema = EMAModel(policy)
    batch = TensorDict(
        {
            "observation": torch.rand(batch_size, HORIZON, OBS_DIM) * 512,
            "action": torch.rand(batch_size, HORIZON, ACTION_DIM) * 512,
        },
        batch_size=[batch_size, HORIZON],
    )
    obs = torch.rand(1, N_OBS_STEPS, OBS_DIM) * 512
    eval_policy = ema.module.eval()
    compiled_policy = copy.deepcopy(eval_policy)
    compiled_policy.compile_for_inference()

    def train_step() -> None:
        optimizer.zero_grad(set_to_none=True)
        loss_module(batch)["loss_diffusion"].backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        optimizer.step()
        ema.update(policy)

    def sample_chunk() -> None:
        eval_policy(obs)

    def sample_compiled_chunk() -> None:
        compiled_policy(obs)

    parameters = count_parameters(policy.denoiser)
    return Subject(variant, preset, parameters, train_step, sample_chunk, sample_compiled_chunk)


def _timed(fn: Callable[[], None]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _steady_times(fn: Callable[[], None], repeats: int) -> list[float]:
    fn()
    return [_timed(fn) for _ in range(repeats - 1)]


def run_preset(
    preset: str,
    variants: list[str],
    *,
    batch_size: int,
    iters: int,
    warmup: int,
    inference_steps: int,
    compiled_chunks: bool,
    chunk_repeats: int,
) -> list[Subject]:
    """Measure all ``variants`` of one preset in interleaved rounds.

    Returns:
        The subjects with ``iters`` timings each (no compiled-chunk timings unless
        ``compiled_chunks``).
    """
    subjects = [make_subject(v, preset, batch_size, inference_steps) for v in variants]
    for round_index in range(warmup + iters):
        steps = [_timed(s.train_step) for s in subjects]
        chunks = [_steady_times(s.sample_chunk, chunk_repeats) for s in subjects]
        compiled = [
            _steady_times(s.sample_compiled_chunk, chunk_repeats) if compiled_chunks else []
            for s in subjects
        ]
        if round_index >= warmup:
            for subject, step, chunk, compiled_chunk in zip(
                subjects, steps, chunks, compiled, strict=True
            ):
                subject.step_times.append(step)
                subject.chunk_times += chunk
                subject.compiled_chunk_times += compiled_chunk
    return subjects


def format_table(subjects: list[Subject], batch_size: int, inference_steps: int) -> str:
    """A fixed-width table: parameters, step time, samples/s and chunk latencies (medians)."""
    with_compiled = all(s.compiled_chunk_times for s in subjects)
    header = (
        f"{'variant':<16} {'preset':<6} {'params':>12} {'step ms':>9} "
        f"{'samples/s':>10} {'chunk ms':>9}" + (f" {'compiled ms':>11}" if with_compiled else "")
    )
    lines = [
        f"training step at B={batch_size}; chunk at B=1 with {inference_steps} DDIM steps",
        header,
        "-" * len(header),
    ]
    for s in subjects:
        step = statistics.median(s.step_times)
        chunk = statistics.median(s.chunk_times)
        line = (
            f"{LABELS[s.variant]:<16} {s.preset:<6} {s.parameters:>12,} {1e3 * step:>9.1f} "
            f"{batch_size / step:>10.0f} {1e3 * chunk:>9.1f}"
        )
        if with_compiled:
            line += f" {1e3 * statistics.median(s.compiled_chunk_times):>11.1f}"
        lines.append(line)
    return "\n".join(lines)


def kp_c_dp_c_summary(subjects: list[Subject]) -> str | None:
    """KP-C/DP-C step-time and parameter ratios, saying whether the U-Net widths are equal."""
    by_name = {s.variant: s for s in subjects}
    if "kp_c" not in by_name or "dp_c" not in by_name:
        return None
    kp_c, dp_c = by_name["kp_c"], by_name["dp_c"]
    preset = kp_c.preset
    kp_dims = PRESETS["kp_c"][preset]["down_dims"]
    dp_dims = PRESETS["dp_c"][preset]["down_dims"]
    widths = (
        f"equal widths, down_dims {tuple(dp_dims)}"
        if tuple(kp_dims) == tuple(dp_dims)
        else f"different widths: KP-C {tuple(kp_dims)}, DP-C {tuple(dp_dims)}"
    )
    step_ratio = statistics.median(kp_c.step_times) / statistics.median(dp_c.step_times)
    chunk_ratio = statistics.median(kp_c.chunk_times) / statistics.median(dp_c.chunk_times)
    return (
        f"KP-C/DP-C ({preset}, {widths}): step time x{step_ratio:.2f}, "
        f"chunk latency x{chunk_ratio:.2f}, parameters x{kp_c.parameters / dp_c.parameters:.3f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"], choices=["cpu", "paper"])
    parser.add_argument("--variants", nargs="+", default=list(DENOISERS), choices=DENOISERS)
    parser.add_argument("--batch", type=int, default=256, help="windows per training step")
    parser.add_argument("--iters", type=int, default=10, help="timed rounds per preset")
    parser.add_argument("--warmup", type=int, default=2, help="untimed rounds (compilation)")
    parser.add_argument(
        "--chunk-repeats", type=int, default=3, help="consecutive chunks per round (>= 2)"
    )
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--inference-steps", type=int, default=10, help="DDIM steps per chunk")
    parser.add_argument("--no-compile", action="store_true", help="run the KAN kernels eagerly")
    args = parser.parse_args()
    for name in ("batch", "iters", "threads", "inference_steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.warmup < 0:
        parser.error(f"--warmup must be >= 0, got {args.warmup}")
    if args.chunk_repeats < 2:
        parser.error(f"--chunk-repeats must be >= 2, got {args.chunk_repeats}")
    torch.set_num_threads(args.threads)
    set_compile_enabled(not args.no_compile)
    print(
        f"threads={args.threads} compile={'off' if args.no_compile else 'on'} "
        f"iters={args.iters} warmup={args.warmup} chunk_repeats={args.chunk_repeats} (medians)"
    )
    for preset in args.presets:
        subjects = run_preset(
            preset,
            args.variants,
            batch_size=args.batch,
            iters=args.iters,
            warmup=args.warmup,
            inference_steps=args.inference_steps,
            compiled_chunks=not args.no_compile,
            chunk_repeats=args.chunk_repeats,
        )
        print()
        print(format_table(subjects, args.batch, args.inference_steps))
        summary = kp_c_dp_c_summary(subjects)
        if summary is not None:
            print(summary)


if __name__ == "__main__":
    main()
