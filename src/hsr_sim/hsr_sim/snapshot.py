"""Write a PNG of one seed's start and end states, seen by the head camera.

The end state is where the algorithmic expert's episode ends (success or the horizon).

    python -m hsr_sim.snapshot --seed 3 --out seed3.png --width 256 --height 256
"""

import argparse
from pathlib import Path

import cv2
import numpy as np

from hsr_sim.env import MAX_SEED, HsrClutterEnv
from hsr_sim.expert import Expert, rollout


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="PNG of a seed's start and end head-camera images")
    parser.add_argument("--seed", type=int, default=0, help=f"layout seed in [0, {2**31 - 1}]")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")
    parser.add_argument("--width", type=int, default=128, help="image width in pixels")
    parser.add_argument("--height", type=int, default=128, help="image height in pixels")
    args = parser.parse_args(argv)
    if not 0 <= args.seed <= MAX_SEED:
        parser.error(f"--seed must be an integer in [0, {MAX_SEED}]; got {args.seed}")
    if args.width < 1 or args.height < 1:
        parser.error("--width and --height must be positive")
    if args.out.suffix.lower() != ".png":
        parser.error(f"--out must name a .png file, got {args.out}")
    with HsrClutterEnv(image_width=args.width, image_height=args.height) as env:
        start = env.reset(args.seed).image
        end, info = rollout(env, Expert(limits=env.action_limits), args.seed)
    side_by_side = np.concatenate([start, end.image], axis=1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), cv2.cvtColor(side_by_side, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {args.out}")
    outcome = "success" if info["success"] else "no success"
    print(f"seed {args.seed}: {outcome} after {info['step']} steps; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
