"""Save the latest JPEG of each end-effector camera to a folder, as the link delivers them.

python examples/02_grab_frames.py --count 3                 # into <system temp>/era-frames
python examples/02_grab_frames.py --out my_frames --count 3
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from era_client import TeleopClient
from era_common.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, options_from_args


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_out = Path(tempfile.gettempdir()) / "era-frames"
    parser.add_argument("--out", type=Path, default=default_out, help=f"output folder (default {default_out})")
    parser.add_argument("--count", type=int, default=3, help="frames to save per camera")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for each frame")
    add_zenoh_arguments(parser, default_connect=[DEFAULT_ENDPOINT])
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with TeleopClient(options_from_args(args), prefix=args.prefix) as client:
        info = client.info()
        # A tool's camera (its "tool") sends frames only while that tool is in hand: the others and the fixed ones.
        cameras = [c["name"] for c in info["cameras"] if c.get("tool") in (None, info.get("tool_in_hand"))]
        if not cameras:
            raise SystemExit("the sim server has no cameras (no GL available onboard?)")
        last_seq = dict.fromkeys(cameras)
        for _ in range(args.count):
            for name in cameras:
                client.wait_for(
                    lambda c, n=name: c.latest_frame(n) is not None and c.latest_frame(n).meta["seq"] != last_seq[n],
                    timeout=args.timeout,
                )
                frame = client.latest_frame(name)
                last_seq[name] = frame.meta["seq"]
                path = args.out / f"{name}_{frame.meta['seq']:06d}.jpg"
                path.write_bytes(frame.jpeg)
                print(f"{path} {frame.meta['width']}x{frame.meta['height']} age {frame.age_s:.2f} s")
            time.sleep(0.1)


if __name__ == "__main__":
    main()
