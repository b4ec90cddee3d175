"""Speed of the tactile and audio encoders, for both profiles.

    python benchmarks/encoder_speed.py [--json] [--profiles cpu paper] [--threads 2]

Prints, per profile: the per-frame latency at batch 1 of `Encoders.embed_tactile` (a 240 x 320
GelSight frame) and `Encoders.embed_audio` (a 0.5 s window at 44.1 kHz, spectrogram included), best
of several runs (target for cpu: both together <= 30 ms at 2 threads), and the training throughput
in samples per second: one sample is a tactile frame and its audio window, each through one BYOL /
BYOL-A step (augmentations included) at the profile's batch size (or --train_batch).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import timeit

import numpy as np
import torch

from mimictouch_drake.learning.byol import BYOL, TactileAugment
from mimictouch_drake.learning.byol_a import BYOLA, AudioAugment, SpectrogramStats
from mimictouch_drake.learning.encoders import PROFILES, Encoders
from mimictouch_drake.learning.training import train_image_side


def _best_ms(f, number: int, repeat: int = 5) -> float:
    f()  # warm up
    return min(timeit.repeat(f, number=number, repeat=repeat)) / number * 1e3


def _throughput(profile, batch: int, steps: int, device: str) -> dict:
    rng = np.random.default_rng(0)
    side = train_image_side(profile)
    images = rng.integers(0, 256, (batch, side, side, 3), dtype=np.uint8)
    encoders = Encoders.random(profile.name)
    windows = (0.1 * rng.standard_normal((batch, profile.audio.window_samples))).astype(np.float32)
    log_mels = encoders.log_mels(windows)
    log_mels = SpectrogramStats.of(log_mels).apply(log_mels)
    tactile = BYOL(dataclasses.replace(profile.tactile, device=device))
    audio = BYOLA(dataclasses.replace(profile.audio, device=device))
    t_opt, a_opt = tactile.make_optimizer(), audio.make_optimizer()
    t_aug, a_aug = TactileAugment(profile.tactile), AudioAugment(profile.audio)
    tactile.training_step(images, t_aug, t_opt)  # warm up
    audio.training_step(log_mels, a_aug, a_opt)
    t_tactile = t_audio = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        tactile.training_step(images, t_aug, t_opt)
        t1 = time.perf_counter()
        audio.training_step(log_mels, a_aug, a_opt)
        t_audio += time.perf_counter() - t1
        t_tactile += t1 - t0
    n = batch * steps
    return {"train_batch": batch, "train_samples_per_s": round(n / (t_tactile + t_audio), 2),
            "train_tactile_samples_per_s": round(n / t_tactile, 2),
            "train_audio_samples_per_s": round(n / t_audio, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--profiles", nargs="+", default=["cpu", "paper"], choices=sorted(PROFILES))
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--train_steps", type=int, default=2, help="timed training steps")
    parser.add_argument("--train_batch", type=int, help="training batch (default: the profile's)")
    parser.add_argument("--device", default="cpu", help="torch device for training (cpu, cuda)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (1, 240, 320, 3), dtype=np.uint8)
    window = (0.1 * rng.standard_normal((1, 22050))).astype(np.float32)
    figures = {"threads": args.threads}
    for name in args.profiles:
        encoders = Encoders.random(name)
        tactile_ms = _best_ms(lambda: encoders.embed_tactile(frame), 5)
        audio_ms = _best_ms(lambda: encoders.embed_audio(window), 10)
        spectrogram_ms = _best_ms(lambda: encoders.log_mels(window), 10)
        profile = PROFILES[name]
        figures[name] = {"tactile_ms": round(tactile_ms, 2), "audio_ms": round(audio_ms, 2),
                         "audio_spectrogram_ms": round(spectrogram_ms, 2),
                         "both_ms": round(tactile_ms + audio_ms, 2),
                         **_throughput(profile, args.train_batch or profile.batch_size,
                                       args.train_steps, args.device)}
        if not args.json:
            f = figures[name]
            print(f"{name}: tactile {f['tactile_ms']:.1f} ms + audio {f['audio_ms']:.1f} ms "
                  f"(spectrogram {f['audio_spectrogram_ms']:.1f}) = {f['both_ms']:.1f} ms per frame"
                  f"{'  (target <= 30 ms)' if name == 'cpu' else ''}; training "
                  f"{f['train_samples_per_s']:.1f} samples/s at batch {f['train_batch']} (tactile "
                  f"{f['train_tactile_samples_per_s']:.1f}, audio {f['train_audio_samples_per_s']:.1f})",
                  flush=True)
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
