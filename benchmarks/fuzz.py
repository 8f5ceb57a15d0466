"""Fuzz: random and mutated frames at the daemon while it avoids (benchmarks/harness.py), sent
through the relay of the fault tests (so that they come from the autopilot's address, which is
all a udpout link listens to).

A frame is one of: random bytes (4 in 10; half of them behind a MAVLink magic byte and a
plausible header), a frame the mock really sent with bytes flipped, cut short or run on (4 in
10; its CRC broken, so refused), or a valid frame of a random message with random field values
(NaN, infinities and extremes among them) from a random system other than the autopilot (2 in
10). They go in datagrams of one to eight, at ``--rate`` frames a wall second, while encounters
are flown back to back, until ``--frames`` have been sent.

A frame the mock sent, sent again unchanged, is not in the mix: that is a replay, and on an
unsigned link a replayed HEARTBEAT is the autopilot changing mode (only signing, with
``signing.require_signed_commands``, refuses replays: docs/signing.md, docs/faults.md).

Printed: crashes (an exception logged by the service or the daemon dying; target 0), setpoints
with a NaN or beyond the vehicle's limits (target 0), the separation of each encounter (on the
mock's own positions), and what the service made of the frames.

    .venv/bin/python benchmarks/fuzz.py                    # 10^6 frames
    .venv/bin/python benchmarks/fuzz.py --frames 100000    # a short run
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import struct
import sys
import time

import numpy as np
from harness import PROTECTED_M, Harness, Relay
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.relay import TO_DAEMON

INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
ODD_FLOATS = (math.nan, math.inf, -math.inf, 1e38, -1e38, 0.0, -0.0, 1e-45)
AUTOPILOT = (1, mav.MAV_COMP_ID_AUTOPILOT1)


class Fuzzer:
    """Makes the frames: random, mutated, or valid with random values."""

    def __init__(self, seed: int, real: list) -> None:
        self.rng = np.random.default_rng(seed)
        self.real = real
        """Frames the mock sent (``Frame``s of the relay), to mutate."""
        self.ids = sorted(mav.mavlink_map)
        self.codecs: dict[tuple[int, int], mav.MAVLink] = {}
        self.kinds = {"random": 0, "mutated": 0, "valid": 0}

    def frame(self) -> bytes:
        r = self.rng.random()
        if r < 0.4 or not self.real:
            self.kinds["random"] += 1
            return self._random()
        if r < 0.8:
            self.kinds["mutated"] += 1
            return self._mutated()
        self.kinds["valid"] += 1
        return self._valid()

    def _random(self) -> bytes:
        n = int(self.rng.integers(1, 300))
        data = bytearray(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        if self.rng.random() < 0.5 and n > 10:
            data[0] = mav.PROTOCOL_MARKER_V2 if self.rng.random() < 0.8 else mav.PROTOCOL_MARKER_V1
            data[1] = min(max(n - 12, 0), 255) if self.rng.random() < 0.5 else data[1]
        return bytes(data)

    def _mutated(self) -> bytes:
        data = bytearray(self.real[int(self.rng.integers(len(self.real)))].data)
        how = self.rng.random()
        if how < 0.6:  # flip a few bytes (the CRC no longer holds, in all likelihood)
            for _ in range(int(self.rng.integers(1, 6))):
                i = int(self.rng.integers(0, len(data)))
                data[i] ^= int(self.rng.integers(1, 256))
        elif how < 0.8:  # cut short
            data = data[: int(self.rng.integers(1, len(data)))]
        else:  # run on into garbage: the length byte claims more than the frame holds
            k = int(self.rng.integers(1, 40))
            data[1] = min(data[1] + k, 255)
            data += self.rng.integers(0, 256, k, np.uint8).tobytes()
        return bytes(data)

    def _valid(self) -> bytes:
        for _ in range(20):
            cls = mav.mavlink_map[self.ids[int(self.rng.integers(len(self.ids)))]]
            system = int(self.rng.integers(2, 256))
            component = int(self.rng.integers(0, 256))
            if (system, component) == AUTOPILOT:
                continue
            try:
                fields = zip(cls.fieldtypes, cls.array_lengths, strict=True)
                msg = cls(*(self._value(t, n) for t, n in fields))
                return msg.pack(self._codec(system, component))
            except (struct.error, TypeError, ValueError, OverflowError):
                continue
        return self._random()

    def _value(self, ftype: str, length: int):
        if ftype == "char":
            return self.rng.integers(0, 256, max(length, 1), np.uint8).tobytes()
        if length:
            return [self._value(ftype, 0) for _ in range(length)]
        if ftype in ("float", "double"):
            if self.rng.random() < 0.3:
                return ODD_FLOATS[int(self.rng.integers(len(ODD_FLOATS)))]
            return float(self.rng.normal(0, 1e3))
        lo, hi = INT_RANGES[ftype]
        if self.rng.random() < 0.2:
            return int((lo, hi, 0)[int(self.rng.integers(3))])
        return int(
            self.rng.integers(lo, hi, endpoint=True, dtype=np.int64 if lo < 0 else np.uint64)
        )

    def _codec(self, system: int, component: int) -> mav.MAVLink:
        key = (system, component)
        if key not in self.codecs:
            if len(self.codecs) > 512:
                self.codecs.clear()
            self.codecs[key] = mav.MAVLink(None, system, component)
        codec = self.codecs[key]
        codec.seq = (codec.seq + 1) % 256
        return codec


class Errors(logging.Handler):
    """Counts what the service logs at ERROR or worse (its caught exceptions)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(f"{record.name}: {record.getMessage()}")


def watch_setpoints(daemon, limits) -> dict:
    """Wrap the daemon's link so that every setpoint it sends is checked."""
    seen = {"setpoints": 0, "bad": 0, "worst": []}
    send = daemon.link.send

    def checked(msg) -> bool:
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            seen["setpoints"] += 1
            v = np.array([msg.vx, msg.vy, msg.vz])
            ok = (
                np.all(np.isfinite(v))
                and float(np.linalg.norm(v)) <= limits.max_speed_m_s + 1e-6
                and -limits.max_climb_rate_m_s - 1e-6 <= v[2] <= limits.max_descent_rate_m_s + 1e-6
            )
            if not ok:
                seen["bad"] += 1
                if len(seen["worst"]) < 5:
                    seen["worst"].append(v.tolist())
        return send(msg)

    daemon.link.send = checked
    return seen


async def run(args) -> int:
    logging.basicConfig(level=logging.CRITICAL)
    errors = Errors()
    logging.getLogger("angleshift").addHandler(errors)
    minutes = 600.0  # long enough; the flight ends when the frames are sent
    async with Harness(minutes, args.speedup, args.flavour, background=0, every_s=60.0) as h:
        limits = h.daemon.config.limits
        seen = watch_setpoints(h.daemon, limits)
        real = h.relay.capture(TO_DAEMON, limit=300)  # what the mock sends, to mutate
        fuzz = Fuzzer(args.seed, [])
        fuzz.real = real  # filled as the mock speaks
        sent = {"frames": 0, "datagrams": 0}

        async def inject(relay: Relay) -> None:
            per_tick = args.rate * 0.01
            owed = 0.0
            while sent["frames"] < args.frames:
                owed += per_tick
                while owed >= 1 and sent["frames"] < args.frames:
                    k = min(int(fuzz.rng.integers(1, 9)), args.frames - sent["frames"])
                    relay.send_raw(b"".join(fuzz.frame() for _ in range(k)))
                    sent["frames"] += k
                    sent["datagrams"] += 1
                    owed -= k
                await asyncio.sleep(0.01)

        wall0 = time.monotonic()
        await h.fly(lambda: h.mock.t_s >= 20.0)  # the first encounter is sent at 20 s
        injector = asyncio.create_task(inject(h.relay))
        progress = [time.monotonic() + 10]

        def each_second() -> None:
            if injector.done():
                if not injector.cancelled() and injector.exception() is not None:
                    raise injector.exception()
                h.next_spawn_s = math.inf  # no new encounter once every frame is sent
            if time.monotonic() >= progress[0]:
                progress[0] += 10
                print(f"  {sent['frames']:,} frames sent", flush=True)

        def over() -> bool:
            """Every frame sent, and the encounters flown meanwhile over."""
            t = h.mock.t_s
            return injector.done() and all(e.end_s <= t for e in h.intruders.encounters)

        try:
            await h.fly(over, each_second)
            injector.result()
        finally:
            injector.cancel()
        wall = time.monotonic() - wall0
        d, link = h.daemon, h.daemon.link
        done, kept = h.finished(), h.kept()
        rejected = sum(d.ingest.stats.rejected.values())
        foreign = len(d.ingest._foreign)
    closest = min((e.closest_m for e in done), default=math.nan)
    print(f"fuzz: {sent['frames']:,} frames in {sent['datagrams']:,} datagrams, {wall:.0f} s")
    print(
        f"  of them {fuzz.kinds['random']:,} random, {fuzz.kinds['mutated']:,} mutated, "
        f"{fuzz.kinds['valid']:,} valid from other systems"
    )
    print(
        f"  crashes: {len(errors.records)}" + (f" ({errors.records[:3]})" if errors.records else "")
    )
    print(
        f"  setpoints: {seen['setpoints']:,}, with a NaN or beyond the limits: {seen['bad']}"
        + (f" {seen['worst']}" if seen["worst"] else "")
    )
    print(
        f"  encounters: {len(done)}, kept separation: {len(kept)} "
        f"(closest {closest:.1f} m, protected {PROTECTED_M:g} m)"
    )
    print(
        f"  the link: {link.received:,} messages decoded, {link.bad_frames:,} bad frames; "
        f"ingest rejected {rejected:,} values; {foreign} other systems claiming to be an "
        f"autopilot ignored; traffic shed {d.pipeline.shed:,}; tracks {len(d.world.tracks)}"
    )
    ok = not errors.records and seen["bad"] == 0 and len(kept) == len(done) and done
    print("  targets met" if ok else "  TARGETS MISSED")
    return 0 if ok else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=1_000_000)
    p.add_argument("--rate", type=float, default=8000.0, help="frames a wall second")
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4")
    return asyncio.run(run(p.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
