"""A GIF of one greedy face-off round between two runs (or random / chaser / scripted).

    python scripts/render.py RUN1 RUN2 --out results/round.gif [--swap] [--seed 0]

RUN1 plays group A (``red`` / ``predator``) and RUN2 group B unless ``--swap``. Frames come
from MAgent2's headless ``rgb_array`` renderer (``env.render_frame``): each team in its own
colour (red / blue; predator-prey: predators and prey), the banner shows the alive counts; a
caption above names the sides. No display is needed. Bad input fails with a one-line error
and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run1", help="run directory, 'random', 'chaser' or 'scripted' (group A)")
    p.add_argument("run2", help="run directory, 'random', 'chaser' or 'scripted' (group B)")
    p.add_argument("--out", default="results/round.gif", help="GIF path")
    p.add_argument(
        "--which", default="final", help="final | best | last | averaged | epNNNNN (a snapshot)"
    )
    p.add_argument("--task", default=None, help="task, needed only when both are fixed")
    p.add_argument("--swap", action="store_true", help="RUN1 plays group B instead")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None, help="cap the round length")
    p.add_argument("--fps", type=float, default=8.0)
    p.add_argument("--scale", type=int, default=2, help="integer upscaling of the frames")
    p.add_argument("--every", type=int, default=1, help="keep every N-th frame")
    return p.parse_args(argv)


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with a white strip holding ``text`` on top (PIL's default font)."""
    from PIL import Image, ImageDraw

    h, w = frame.shape[:2]
    img = Image.new("RGB", (w, h + 14), (255, 255, 255))
    img.paste(Image.fromarray(frame), (0, 14))
    ImageDraw.Draw(img).text((3, 1), text, fill=(0, 0, 0))
    return np.asarray(img)


def record_round(
    side_a: Any, side_b: Any, task: str, task_options: dict[str, Any], seed: int
) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Play one greedy round (``side_a`` as group A) and return its frames and result."""
    from tensordict.nn import set_interaction_type

    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.faceoff import pair_policy

    base = make_env(task, **{**task_options, "num_envs": 1, "seed": seed})
    ga, gb = base.group_names[:2]
    # the face-off's own wiring: each side's radius and slot order, primers, reset hooks
    env, policy, hooks = pair_policy(base, side_a, side_b, torch.Generator().manual_seed(seed))
    for hook in hooks:
        hook()
    frames = []
    steps = 0
    with set_interaction_type("deterministic"), torch.no_grad():
        td = env.reset()
        frames.append(base.render_frame(0))
        while True:
            td = env.step(policy(td))
            steps += 1
            frames.append(base.render_frame(0))
            nxt = td.get("next")
            if bool(nxt.get("done").all()):
                break
            td = env.step_mdp(td)
    result = {
        "steps": steps,
        f"{ga}_alive": int(nxt.get((ga, "mask")).sum()),
        f"{gb}_alive": int(nxt.get((gb, "mask")).sum()),
    }
    return frames, result


def main(argv: list[str] | None = None) -> int:
    """Render the round; return the exit code."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    import imageio.v2 as imageio

    from gamfq_trl.evaluation.runs import check_same_task, eval_env_options, load_run

    try:
        s1, s2 = load_run(args.run1, args.which), load_run(args.run2, args.which)
        task = check_same_task(s1, s2, task=args.task)
        opts = eval_env_options([s1, s2], task)
        if args.max_steps:
            opts["max_steps"] = args.max_steps
        if args.scale < 1 or args.every < 1:
            raise ValueError(f"--scale {args.scale} and --every {args.every} must be >= 1")
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    side_a, side_b = (s2, s1) if args.swap else (s1, s2)
    frames, result = record_round(side_a, side_b, task, opts, args.seed)
    frames = frames[:: args.every] + ([frames[-1]] if (len(frames) - 1) % args.every else [])
    if args.scale > 1:
        frames = [f.repeat(args.scale, 0).repeat(args.scale, 1) for f in frames]
    text = f"A: {side_a.label}  vs  B: {side_b.label}"
    frames = [caption(f, text) for f in frames]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(out, frames, duration=1000.0 / args.fps, loop=0)
    print(f"wrote {out}: {len(frames)} frames; {result}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
