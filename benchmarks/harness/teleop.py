"""What several benchmarks drive and record through a ``TeleopClient``: the turning wrist, the camera
frames and joint states received, and the link flags of the programs they start."""

from __future__ import annotations

import contextlib
import threading
import time
import zlib

import numpy as np

from console.client import TeleopClient
from era_common.cameras import FIXED_CAMERA_NAMES
from era_common.zenoh_session import ZenohOptions
from harness.stats import seq_gaps

CAMERAS = FIXED_CAMERA_NAMES  # DOM order of the panes drawn with the cutter in hand (registry order)


def link_args(endpoint_flag: str, endpoint: str) -> list[str]:
    """``era-sim``/``era-console`` flags: ``endpoint_flag endpoint``, a zero-delay link, INFO logging."""
    return [endpoint_flag, endpoint, "--up-delay", "0", "--down-delay", "0", "--log-level", "INFO"]


def peer_client(endpoint: str) -> TeleopClient:
    """A ``TeleopClient`` of its own Zenoh peer session, connected to ``endpoint``."""
    return TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]))


#: Wrist goals the driver alternates between (rad): both cameras ride on the last link, so their
#: images change every frame while the wrist turns. A still scene gives ``unchanged`` frames (the same
#: JPEG, a fresh stamp), so the page would show no new frame.
WRIST_GOALS = (np.array([0.0, 0.0, 0.0, 0.0, 0.35, 0.35]), np.array([0.0, 0.0, 0.0, 0.0, -0.35, -0.35]))
SWITCH_WITHIN_RAD = 0.08  # send the other goal before the arm stops: it never stands still


class Driver:
    """Keeps the wrist turning back and forth (joints 5 and 6) through ``client``, from a thread."""

    def __init__(self, client: TeleopClient):
        self.client = client
        self._stop = threading.Event()
        self._goal = 0
        self.commands = 0
        self._thread = threading.Thread(target=self._run, name="bench-driver", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        with contextlib.suppress(TimeoutError):
            self.client.wait_for(lambda c: c.state() is not None, timeout=60)
        self.client.move_joints(WRIST_GOALS[self._goal])
        self.commands += 1
        while not self._stop.wait(0.05):
            state = self.client.state()
            if state is None:
                continue
            if np.max(np.abs(np.array(state["position"]) - WRIST_GOALS[self._goal])) < SWITCH_WITHIN_RAD:
                self._goal = 1 - self._goal
                self.client.move_joints(WRIST_GOALS[self._goal])
                self.commands += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


class FrameRecorder:
    """A ``TeleopClient`` of its own: per camera frame, (camera, seq, arrival wall s, crc32, size)."""

    def __init__(self, endpoint: str):
        self.client = peer_client(endpoint)
        self._lock = threading.Lock()
        self.frames: list[tuple[str, int, float, int, int]] = []
        self.sample_jpeg: bytes | None = None
        self.client.add_listener(self._on)

    def _on(self, kind: str, body: dict) -> None:
        if not kind.startswith("camera/"):
            return
        frame = self.client.latest_frame(kind[len("camera/") :])
        if frame is None or frame.meta.get("seq") != body.get("seq"):
            return  # overtaken by a newer frame already (not seen so far)
        with self._lock:
            self.frames.append(
                (frame.camera, frame.meta["seq"], frame.received_s, zlib.crc32(frame.jpeg), len(frame.jpeg))
            )
            if frame.meta.get("width") == 640 and frame.meta.get("height") == 480:
                self.sample_jpeg = frame.jpeg

    def snapshot(self) -> list[tuple[str, int, float, int, int]]:
        with self._lock:
            return list(self.frames)

    def count(self, t0: float, t1: float) -> dict[str, tuple[int, int]]:
        """Per camera: frames that arrived in [t0, t1) and how many of them differ from the one before."""
        counts = {name: [0, 0] for name in CAMERAS}
        previous: dict[str, int] = {}
        for camera, _seq, t, crc, _n in self.snapshot():
            if camera not in counts:
                continue
            if t0 <= t < t1:
                counts[camera][0] += 1
                counts[camera][1] += previous.get(camera) != crc
            previous[camera] = crc
        return {name: (n, changed) for name, (n, changed) in counts.items()}

    def close(self) -> None:
        self.client.close()


class TelemetryRecorder:
    """Records what one ``TeleopClient`` receives: joint states (arrival, stamp, sim_time, seq) and
    camera frames (arrival, seq) per camera, while ``recording`` is set."""

    def __init__(self, client: TeleopClient, recording: bool = True):
        self.client = client
        self.recording = recording
        self.states: list[tuple[float, float, float, int]] = []
        self.frames: dict[str, list[tuple[float, int]]] = {name: [] for name in CAMERAS}
        client.add_listener(self._on)

    def _on(self, kind: str, body: dict) -> None:
        if not self.recording:
            return
        now = time.time()
        if kind == "joint_states":
            self.states.append((now, float(body["stamp"]), float(body["sim_time"]), int(body["seq"])))
        elif kind.startswith("camera/") and kind[len("camera/") :] in self.frames:
            self.frames[kind[len("camera/") :]].append((now, int(body["seq"])))

    def stats(self, t0: float, t1: float) -> dict:
        """Numbers over the arrivals in [t0, t1): joint states/s, real-time factor (sim_time span /
        stamp span), seq gaps, longest pause between arrivals, arrival - stamp p50/p99/max (ms),
        camera fps and frame seq gaps per camera."""
        span = t1 - t0
        win = [s for s in self.states if t0 <= s[0] < t1]
        out: dict = {"states": len(win), "states_hz": len(win) / span}
        if len(win) >= 2:
            arrival, stamp, sim_time, seq = (np.array(c) for c in zip(*win, strict=True))
            steps = np.diff(seq.astype(int))
            delay_ms = (arrival - stamp) * 1e3
            out |= {
                "rtf": float((sim_time[-1] - sim_time[0]) / (stamp[-1] - stamp[0])),
                "seq_missing": seq_gaps(seq.astype(int).tolist()),
                "seq_largest_gap": int(max(0, steps.max() - 1)),
                "arrival_gap_max_ms": float(np.diff(arrival).max() * 1e3),
                "delay_ms": [float(np.percentile(delay_ms, q)) for q in (50, 99, 100)],
            }
        else:
            out |= {"rtf": float("nan"), "seq_missing": 0, "seq_largest_gap": 0, "arrival_gap_max_ms": float("nan")}
            out["delay_ms"] = [float("nan")] * 3
        out["fps"], out["frame_seq_missing"] = {}, {}
        for name, items in self.frames.items():
            frames = [f for f in items if t0 <= f[0] < t1]
            out["fps"][name] = len(frames) / span
            out["frame_seq_missing"][name] = seq_gaps([s for _, s in frames])
        return out
