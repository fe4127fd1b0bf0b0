"""Soak run: stream seeded random and structured frames into emulated drives and check the robustness
properties on every frame, for as many frames as asked (10^7 take 25 to 35 minutes on one core).

Usage (from the repository root)::

    python -m tests.robustness.soak --frames 10000000 --seed 1

It runs episodes, each on a fresh drive, until ``--frames`` frames have been fed, then stops by itself:

- stream episodes: :class:`tests.robustness.harness.FrameSource` with a traffic profile taken in turn
  (balanced, SDO, PDO and SYNC, NMT and guarding, noise), checked by :class:`~tests.robustness.harness.Watched`
  (no exception out of the core, legal CiA 402 states and transitions, dictionary values within type and
  limits, silence in NMT Stopped, nothing on other nodes' SDO identifiers);
- SDO episodes: client actions drawn from the seed and checked answer by answer against the SDO model of
  :mod:`tests.robustness.sdo_oracle`.

A progress line goes out about every tenth of the run, and a final line says ``OK`` or shows the first
violation with the frames that led to it (exit status 1). The same ``--seed`` gives the same run.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections.abc import Sequence

from canopen_dict.spec import EntrySpec
from epos import DriveConfig

from .harness import FrameSource, PropertyViolation, Watched, spec
from .test_fuzz_frames import PROFILES
from .test_sdo_oracle import LONG, WRITABLE, Client

#: Steps of one stream episode: long enough to reach the powered states, time-outs and resets, short
#: enough that each episode starts a fresh drive often.
EPISODE_STEPS = 4000
#: Actions of one SDO oracle episode.
SDO_EPISODE_ACTIONS = 400
#: One episode in this many is an SDO oracle episode.
SDO_EVERY = 4

_ENTRIES: list[EntrySpec] = list(spec().entries())


def _address(rng: random.Random, pool: Sequence[EntrySpec] = _ENTRIES) -> tuple[int, int]:
    r = rng.random()
    if r < 0.75:
        e = rng.choice(pool)
        return e.index, e.subindex
    if r < 0.9:
        return rng.choice(pool).index, rng.randrange(256)
    return rng.randrange(0x10000), rng.randrange(256)


def sdo_action(rng: random.Random) -> tuple:  # type: ignore[type-arg]
    """One client action of the SDO oracle test (the same vocabulary as its hypothesis strategy)."""
    kind = rng.choices(
        ["upload", "upload-long", "download", "seg-download", "dl-segment", "ul-segment", "abort", "block",
         "ccs7", "short", "remote", "extended", "other-node", "nmt", "wait"],
        weights=[3, 3, 4, 3, 6, 5, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    )[0]
    if kind == "upload":
        return ("upload", _address(rng))
    if kind == "upload-long":
        return ("upload", _address(rng, LONG))
    if kind == "download":
        return ("download", _address(rng, WRITABLE), rng.randrange(8), rng.choice(["exact", "exact", "0x22", "any-n"]))
    if kind == "seg-download":
        return ("seg-download", _address(rng, WRITABLE), rng.random() < 0.5, rng.choice([0, 0, 0, 1, -1, 9]))
    if kind == "dl-segment":
        return ("dl-segment", rng.randrange(8), rng.random() < 0.15, rng.random() < 0.5, rng.randbytes(7))
    if kind == "ul-segment":
        return ("ul-segment", rng.random() < 0.15)
    if kind == "abort":
        return ("abort", _address(rng))
    if kind == "block":
        return ("block", rng.choice([0xA0, 0xA1, 0xA4, 0xC0, 0xC2, 0xC4, 0xC6, 0xDF]), _address(rng))
    if kind == "ccs7":
        return ("ccs7", rng.randrange(32))
    if kind == "short":
        return ("short", rng.randbytes(rng.randrange(8)))
    if kind == "remote":
        return ("remote", rng.randrange(9))
    if kind == "extended":
        return ("extended", rng.randbytes(8))
    if kind == "other-node":
        return ("other-node", rng.choice([1, 2, 4, 6, 127]), rng.randbytes(8))
    if kind == "nmt":
        return ("nmt", rng.choice([0x01, 0x02, 0x80, 0x81, 0x82]))
    return ("wait", rng.randint(1, 40))


def _stream_episode(rng: random.Random, profile: str, steps: int, guards: bool) -> int:
    node_id = rng.choice([1, 5, 64, 127, rng.randint(1, 127)])  # COB-IDs and $NODEID defaults vary with it
    watched = Watched(node_id, DriveConfig(sdo_timeout_us=20_000), guard_known_bugs=guards)
    watched.run(FrameSource(rng, node_id, mix=PROFILES[profile]).steps(steps), dictionary_every=256)
    return watched.frames_fed


def _sdo_episode(rng: random.Random, actions: int) -> int:
    client = Client()
    for _ in range(actions):
        act = sdo_action(rng)
        client.act(act)
        if client.failures:
            raise PropertyViolation("\n".join(client.failures) + "\n" + client.watched.report())
    client.watched.check_dictionary()
    return client.watched.frames_fed


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.robustness.soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=float, default=1e6, help="frames to feed in all (default 1e6; 1e7 for a soak)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the whole run (default 0)")
    parser.add_argument("--no-guards", action="store_true", help="leave out the stand-ins for known, reported bugs")
    args = parser.parse_args(argv)
    target = int(args.frames)
    if target <= 0:
        parser.error("--frames must be positive")
    profiles = sorted(PROFILES)
    fed = 0
    episode = 0
    next_report = max(1, target // 10)
    start = time.perf_counter()
    print(f"soak: {target} frames, seed {args.seed}, {'no guards' if args.no_guards else 'known-bug guards on'}", flush=True)
    try:
        while fed < target:
            rng = random.Random(f"{args.seed}:{episode}")
            if episode % SDO_EVERY == SDO_EVERY - 1:
                fed += _sdo_episode(rng, SDO_EPISODE_ACTIONS)
            else:
                fed += _stream_episode(rng, profiles[episode % len(profiles)], EPISODE_STEPS, not args.no_guards)
            episode += 1
            if fed >= next_report or fed >= target:
                elapsed = time.perf_counter() - start
                print(f"soak: {fed} frames in {episode} episodes, {elapsed:.1f} s ({fed / elapsed:.0f} frames/s)", flush=True)
                next_report += max(1, target // 10)
    except PropertyViolation as violation:
        elapsed = time.perf_counter() - start
        print(violation, flush=True)
        print(f"soak: FAILED in episode {episode} (seed {args.seed}), {fed} frames fed before it, {elapsed:.1f} s", flush=True)
        return 1
    elapsed = time.perf_counter() - start
    print(f"soak: OK, {fed} frames in {episode} episodes, seed {args.seed}, {elapsed:.1f} s, 0 violations", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
