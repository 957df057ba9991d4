"""Small images: the windowed painters with and without a coarse scale first, one run.

Below four windows a side (164 px for the 41 px window), the rule "the coarsest window is at most
half the image's short side" leaves scale 1 alone, and a low stroke budget then leaves white gaps:
ten strokes per 41 x 41 window, windows placed where the error is, cannot cover the canvas. The
painter's default now never has fewer than two scales. This script paints every image, at every
short side and budget, with each windowed agent (as ``paint-rl paint --agent NAME`` builds it:
the bundled policy at its default proposals, least-squares colours) under two scale lists:

* ``1``: scale 1 only, the rule before (``--scales 1``);
* ``default``: :meth:`PainterConfig.scales_for` (``2,1`` below 328 px).

Both lists split the budget by ``s ** -2`` alone (``PainterConfig(coarse_floor=False)``), to
measure the scale list by itself; ``--coarse-floor`` paints both with the painter's default floor
for the coarsest scale (``PainterConfig.budgets``; with the list ``1`` it does nothing).

Each image is resized (bicubic) so that its short side is each of ``--shorts``, keeping its
aspect. The table gives, per agent, short side and budget, the mean PSNR and cumulative reward of
each scale list over the images, how many images the default won (PSNR) and the mean seconds. One
torch thread, both lists of a case back to back.

    PYTHONPATH=. python bench/small_images.py [--images astronaut,coffee,rocket] [--shorts 64,100,150]
        [--strokes 100,300,1000] [--agents policy,greedy-window] [--out outputs/bench/small_images.json]
        [--figure docs/img/small_images.png] [--coarse-floor]

``--figure``: the first image at the first short side and budget, painted by the first agent, as
target | scale 1 only | default, each enlarged 2x (nearest), as a PNG.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from _report import write_json
from stop_rule import load_images


def resized(image: np.ndarray, short: int) -> np.ndarray:
    """``image`` resized (bicubic) so that its short side is ``short``, aspect kept."""
    from PIL import Image

    h, w = image.shape[:2]
    f = short / min(h, w)
    size = (max(short, round(w * f)), max(short, round(h * f)))
    return np.asarray(Image.fromarray(image).resize(size, Image.BICUBIC))


def paint(
    image: np.ndarray, agent_name: str, strokes: int, scales, seed: int = 0, out_dir=None, **settings
) -> dict:
    """One painting with ``agent_name`` under ``scales`` (``None``: the default) and any other
    :class:`PainterConfig` ``settings``, without polish; its metrics (and the painting's files in
    ``out_dir``, if given)."""
    from paint_rl.painter.agents import DEFAULT_PROPOSALS, make_agent
    from paint_rl.painter.painter import PainterConfig, paint_image

    agent = make_agent(agent_name, seed=seed, policy_color="optimal", proposals=DEFAULT_PROPOSALS)
    config = PainterConfig.for_policy(getattr(agent, "options", {}), scales=scales, polish=0, **settings)
    return paint_image(
        image, agent=agent, strokes=strokes, seed=seed, config=config, gif=False, out_dir=out_dir
    )


def figure(
    image: np.ndarray,
    agent_name: str,
    strokes: int,
    path: str,
    floor: bool = False,
    lists: tuple = (("1", (1,)), ("default", None)),
    zoom: int = 2,
) -> None:
    """target | a painting under each of ``lists`` (``(label, scales)``; by default scale 1 only,
    then the default), side by side, enlarged ``zoom`` times (nearest), written to ``path``."""
    import tempfile

    from PIL import Image

    panels = [Image.fromarray(image)]
    with tempfile.TemporaryDirectory() as tmp:
        for label, scales in lists:
            paint(image, agent_name, strokes, scales, out_dir=f"{tmp}/{label}", coarse_floor=floor)
            panels.append(Image.open(f"{tmp}/{label}/painting.png").convert("RGB"))
    w, h = panels[0].size
    sheet = Image.new("RGB", (len(panels) * (zoom * w + 4) - 4, zoom * h), "white")
    for i, panel in enumerate(panels):
        sheet.paste(panel.resize((zoom * w, zoom * h), Image.NEAREST), (i * (zoom * w + 4), 0))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    sheet.quantize(256).save(path, optimize=True)  # a palette keeps the PNG small
    print(f"wrote {path}")


def painting_parser(doc: str, strokes: str, out: str) -> argparse.ArgumentParser:
    """The options the painting benches share: ``--images`` (the policy's training images by
    default), ``--strokes`` (comma-separated budgets), ``--agents`` (the windowed ones) and ``--out``."""
    p = argparse.ArgumentParser(description=doc.split("\n")[0])
    p.add_argument("--images", default="astronaut,coffee,rocket")
    p.add_argument("--strokes", default=strokes)
    p.add_argument("--agents", default="policy,greedy-window")
    p.add_argument("--out", default=out)
    return p


def measured(metrics: dict) -> dict:
    """The row fields of one painting's metrics: its scales, PSNR, cumulative reward, seconds."""
    return dict(
        scale_list=metrics["scales"],
        psnr=metrics["psnr"],
        reward=metrics["cumulative_reward"],
        seconds=metrics["seconds"],
    )


def compared(label: str, first: list[dict], second: list[dict]) -> dict:
    """Two lists' paintings of the same images, in the same order: the mean PSNR, reward and
    seconds of each (``psnr_LABEL`` for ``first``, ``psnr_default`` for ``second``, ...), and in
    how many images ``second`` painted the higher PSNR (``default_wins``)."""
    out: dict = {"images": len(first)}
    for key in ("psnr", "reward", "seconds"):
        out[f"{key}_{label}"] = float(np.mean([x[key] for x in first]))
        out[f"{key}_default"] = float(np.mean([x[key] for x in second]))
    out["default_wins"] = int(sum(d["psnr"] > o["psnr"] for o, d in zip(first, second, strict=True)))
    return out


def summarise(rows: list[dict]) -> list[dict]:
    """Per (agent, short side, budget): the two lists' mean PSNR, reward and seconds, and wins."""
    cases: dict[tuple, dict] = {}
    for r in rows:
        cases.setdefault((r["agent"], r["short"], r["strokes"]), {}).setdefault(r["scales"], []).append(r)
    return [
        dict(agent=agent, short=short, strokes=strokes, **compared("1", by["1"], by["default"]))
        for (agent, short, strokes), by in cases.items()
    ]


def main() -> None:
    p = painting_parser(__doc__, "100,300,1000", "outputs/bench/small_images.json")
    p.add_argument("--shorts", default="64,100,150")
    p.add_argument("--figure", default=None, help="PNG: target | scale 1 only | default (first case)")
    p.add_argument("--coarse-floor", action="store_true", help="both lists with the coarsest scale's floor")
    args = p.parse_args()
    torch.set_num_threads(1)
    shorts = [int(v) for v in args.shorts.split(",")]
    if min(shorts) < 41:
        raise SystemExit("--shorts must be at least 41 (the window)")
    budgets = [int(v) for v in args.strokes.split(",")]
    images = load_images(args.images, None, None)
    if args.figure:
        figure(
            resized(images[0][1], shorts[0]),
            args.agents.split(",")[0],
            budgets[0],
            args.figure,
            args.coarse_floor,
        )
    rows = []
    for name, image in images:
        for short in shorts:
            small = resized(image, short)
            for agent in args.agents.split(","):
                for strokes in budgets:
                    for label, scales in (("1", (1,)), ("default", None)):
                        m = paint(small, agent, strokes, scales, coarse_floor=args.coarse_floor)
                        rows.append(
                            dict(
                                image=name,
                                short=short,
                                agent=agent,
                                strokes=strokes,
                                scales=label,
                                **measured(m),
                            )
                        )
                    print(f"{name} {short} {agent} {strokes}: done", flush=True)
    table = summarise(rows)
    print(
        f"{'agent':14s} {'short':>5s} {'strokes':>7s} | {'PSNR 1':>7s} {'default':>7s} | "
        f"{'reward 1':>8s} {'default':>7s} | {'wins':>5s} | {'s 1':>5s} {'default':>7s}"
    )
    for t in table:
        print(
            f"{t['agent']:14s} {t['short']:5d} {t['strokes']:7d} | {t['psnr_1']:7.2f} {t['psnr_default']:7.2f} | "
            f"{t['reward_1']:8.2f} {t['reward_default']:7.2f} | {t['default_wins']:2d}/{t['images']:<2d} | "
            f"{t['seconds_1']:5.2f} {t['seconds_default']:7.2f}"
        )
    write_json(
        args.out, {"images": args.images, "coarse_floor": args.coarse_floor, "rows": rows, "table": table}
    )


if __name__ == "__main__":
    main()
