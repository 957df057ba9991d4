"""How much a selection head learns offline: fit a spatial mixture's ``pick`` head (``model.pick``)
on its own frozen features, in DAgger rounds, and validate the deterministic policy (K = 1).

Each round paints ``--patches`` training-image patches of each start kind (seeded sets cut as the
benchmarks are, seeds 1000 + round: never the benchmark sets nor the validation sets) with the
current deterministic policy, and keeps every step's trunk features, cell logits and the exact
one-step gains of all the cells' mean strokes (own colour). The head (the trunk, the mixture and
the critic stay frozen) is then fitted on all the rounds' states by the cross-entropy of
``algo.search_cell_weight`` (``--temperature``: 0, the best cell; t > 0, the softmax of the
standardised gains over t), and the policy is validated (``--n`` patches a kind, seed 4321, on the
training images and on ``--images``). Prints the validation scores and the held-out states' regret
(gain of the best cell's mean minus the chosen one's, x 1e3) each round; writes JSON; ``--save``
writes the last round's policy as a checkpoint that ``paint-rl evaluate`` and ``paint-rl paint`` load.

    PYTHONPATH=. python bench/pick_fit.py outputs/s19/prior_D [--width 32] [--temperature 0]
        [--rounds 2] [--patches 1000] [--epochs 15] [--n 200] [--images DIR] [--fit-seed 0] [--save PATH]
        [--out outputs/bench/pick_fit.json]
"""

from __future__ import annotations

import argparse
import time

import torch
from _report import write_json


def features(net, observation):
    """The pick head's inputs on a batch of observations: the trunk's cell features and global
    features, and the mixture's cell logits (all without gradient)."""
    with torch.no_grad():
        cells, glob = net.features(observation)
        logits, loc = net.heads(cells, glob)[:2]
    return cells, glob, logits, loc


def recorder(actor, decoder, store: dict, env_kwargs: dict | None = None):
    """An env policy: the actor's deterministic action, keeping each state's features and gains
    (scored with the env's brush and opacity from ``env_kwargs``)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from paint_rl.learn.models import squash
    from paint_rl.learn.search_bc import score_actions

    net = actor.module[0].module
    kw = env_kwargs or {}
    stroke = {"brush": kw.get("brush"), "alpha": float(kw.get("alpha", 1.0))}

    def policy(td):
        cells, glob, logits, loc = features(net, td["observation"])
        gains, _ = score_actions(
            td["canvas"], td["target"], td["position"], squash(loc), decoder, colors="own", **stroke
        )
        for key, value in (("cells", cells), ("glob", glob), ("logits", logits), ("gains", gains)):
            store.setdefault(key, []).append(value)
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            return actor(td)

    return policy


def regret(net, data, rows) -> tuple[float, float]:
    """Mean (best cell's gain - chosen cell's gain) x 1e3 over ``rows``, with the head and without it."""
    with torch.no_grad():
        scores = data["logits"][rows] + net.pick(data["cells"][rows], data["glob"][rows], net.trunk._run)
        g = data["gains"][rows]
        best = g.max(-1).values
        head = best - g.gather(1, scores.argmax(-1, keepdim=True))[:, 0]
        plain = best - g.gather(1, data["logits"][rows].argmax(-1, keepdim=True))[:, 0]
    return 1e3 * float(head.mean()), 1e3 * float(plain.mean())


def fit(net, data, *, epochs: int, lr: float, temperature: float, batch: int, generator) -> dict:
    """Fit ``net.pick`` on ``data`` (a tenth held out) by the cell term's cross-entropy
    (``SearchCloneLoss``'s, :func:`~paint_rl.learn.search_bc.cell_choice_loss`); the held-out
    regret before and after."""
    from paint_rl.learn.search_bc import cell_choice_loss

    n = data["gains"].shape[0]
    order = torch.randperm(n, generator=generator)
    held, train = order[: max(1, n // 10)], order[max(1, n // 10) :]
    before = regret(net, data, held)[0]
    opt = torch.optim.Adam(net.pick.parameters(), lr=lr)
    for _ in range(epochs):
        shuffled = train[torch.randperm(len(train), generator=generator)]
        for lo in range(0, len(shuffled), batch):
            rows = shuffled[lo : lo + batch]
            scores = data["logits"][rows] + net.pick(data["cells"][rows], data["glob"][rows], net.trunk._run)
            loss = cell_choice_loss(scores, data["gains"][rows], temperature)
            opt.zero_grad()
            loss.backward()
            opt.step()
    after, plain = regret(net, data, held)
    return {
        "states": n,
        "held_regret_before": before,
        "held_regret_after": after,
        "held_regret_no_head": plain,
    }


def with_head(checkpoint: str, width: int):
    """``(actor, data, cfg)``: the checkpoint's spatial actor rebuilt with a fresh ``width``-channel
    pick head (zero output: the checkpoint's policy), the checkpoint's payload and its config."""
    from omegaconf import OmegaConf

    from paint_rl.learn.models import grow_state
    from paint_rl.train.builders import build_models
    from paint_rl.train.checkpoint import check_policy, find_checkpoint, load_checkpoint

    path = find_checkpoint(checkpoint)
    data = load_checkpoint(path)
    cfg = check_policy(data, path)
    if cfg.model.name != "spatial":
        raise SystemExit(
            f"{path}: a selection head needs the spatial mixture actor, not model.name={cfg.model.name}"
        )
    OmegaConf.set_struct(cfg, False)
    cfg.model.pick = int(width)
    cfg.device = "cpu"
    actor, critic = build_models(cfg)
    state = {k: v for k, v in data["actor"].items() if ".pick." not in k}  # a head already there is refitted
    grow_state(actor, state)
    critic.load_state_dict(data["critic"])
    return actor.eval(), critic.eval(), data, cfg


def save(path: str, actor, critic, data: dict, cfg) -> None:
    from omegaconf import OmegaConf

    from paint_rl.train.builders import model_signature
    from paint_rl.train.checkpoint import load_policy, save_checkpoint

    payload = {k: data[k] for k in ("frames", "iteration", "elapsed", "history") if k in data}
    payload.update(
        actor=actor.state_dict(),
        critic=critic.state_dict(),
        config=OmegaConf.to_yaml(cfg, resolve=True),
        signature=model_signature(cfg),
    )
    out = save_checkpoint(path, payload)
    load_policy(out)  # loads exactly as the painter will
    print(f"saved {out}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="a spatial-mixture run or checkpoint")
    parser.add_argument("--width", type=int, default=32, help="channels of the pick head")
    parser.add_argument("--temperature", type=float, default=0.0, help="0: the best cell; > 0: soft target")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--patches", type=int, default=1000, help="patches of each start kind a round")
    parser.add_argument("--epochs", type=int, default=15)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--n", type=int, default=200, help="validation patches of each kind")
    parser.add_argument("--seed", type=int, default=4321, help="validation sets' seed")
    parser.add_argument("--images", default=None, help="image folder/file for a second validation")
    parser.add_argument(
        "--fit-seed", type=int, default=0, help="seeds the head's initial weights and the shuffles"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--save", default=None, help="write the fitted policy here")
    parser.add_argument("--out", default="outputs/bench/pick_fit.json")
    args = parser.parse_args()
    for name in ("width", "rounds", "patches", "epochs", "batch", "n"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} must be >= 1")
    if args.temperature < 0:
        raise SystemExit("--temperature must be >= 0")

    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from paint_rl.envs.benchmarks import evaluate, make_validation_sets
    from paint_rl.envs.data import ImageSource
    from paint_rl.learn.search_bc import decoder_for
    from paint_rl.train.builders import env_stroke_kwargs

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.fit_seed)  # the head's initial weights
    generator = torch.Generator().manual_seed(args.fit_seed)
    actor, critic, data, cfg = with_head(args.checkpoint, args.width)
    net = actor.module[0].module
    env_kw = env_stroke_kwargs(cfg.env)  # the checkpoint's strokes: reach, widths, brush, opacity
    decoder = decoder_for(int(cfg.env.canvas_size), env_kw)
    train_images = ImageSource.builtin().split()[0]
    groups = {"train": make_validation_sets(train_images, args.n, args.seed)}
    if args.images:
        groups["images"] = make_validation_sets(ImageSource.from_spec(args.images), args.n, args.seed)

    def validate() -> dict:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return {
                f"{g}/{b.name}": evaluate(actor, b, env_kwargs=env_kw)["score"]
                for g, sets in groups.items()
                for b in sets
            }

    start = time.perf_counter()
    rows = [{"round": -1, **validate()}]
    print("before:", ", ".join(f"{k} {v:.2f}" for k, v in rows[0].items() if k != "round"), flush=True)
    store: dict = {}
    for r in range(args.rounds):
        for bench in make_validation_sets(train_images, args.patches, 1000 + r):
            evaluate(recorder(actor, decoder, store, env_kw), bench, env_kwargs=env_kw)
        stacked = {k: torch.cat(v) for k, v in store.items()}
        fitted = fit(
            net,
            stacked,
            epochs=args.epochs,
            lr=args.lr,
            temperature=args.temperature,
            batch=args.batch,
            generator=generator,
        )
        row = {"round": r, **fitted, **validate(), "seconds": time.perf_counter() - start}
        rows.append(row)
        scores = ", ".join(f"{k} {v:.2f}" for k, v in row.items() if "/" in k)
        print(
            f"round {r}: {fitted['states']} states, held-out regret {fitted['held_regret_before']:.3f} -> "
            f"{fitted['held_regret_after']:.3f} (no head {fitted['held_regret_no_head']:.3f}); {scores}; "
            f"{row['seconds']:.0f} s",
            flush=True,
        )
    print("| round | " + " | ".join(k for k in rows[0] if k != "round") + " |")
    for row in rows:
        print(f"| {row['round']} | " + " | ".join(f"{row[k]:.2f}" for k in rows[0] if k != "round") + " |")
    if args.save:
        save(args.save, actor, critic, data, cfg)
    write_json(args.out, {"checkpoint": args.checkpoint, "args": vars(args), "rounds": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
