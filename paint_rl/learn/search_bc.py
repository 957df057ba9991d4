"""Search-improved cloning: the policy proposes strokes, the exact renderer picks the best.

The learned painter is far below the greedy search (:mod:`paint_rl.envs.greedy`) it should amortise.
This module closes the loop between the two:

* :func:`policy_proposals`: ``K`` strokes from the actor's Gaussian in pre-tanh ("logit") space,
  its mean (the deterministic action) first; :func:`mixture_proposals` the same for the spatial
  mixture actor (:mod:`paint_rl.learn.spatial`), and :func:`actor_proposals` either, from the actor.
* :func:`score_actions`: the exact one-step loss decrease of every candidate, from the greedy
  search's closed forms (:func:`paint_rl.envs.greedy._candidate_deltas`: two batched matrix products over
  the coverage maps, nothing composited), each candidate scored both in its own colour and in its
  least-squares colour; optionally plus the critic's value of the candidate's next state.
* :class:`SearchPolicy`: a TensorDict policy for the env (and TorchRL's ``Collector``) that writes
  the searched stroke (``"search_action"``) and executes it on a share of the steps, the
  policy's own mean action on the others (DAgger-like: the cloned states are the learner's own).
  With ``uniform=0`` and ``explore=1`` it is the run-time "learned search" (best of ``K``
  proposals), used by ``paint-rl evaluate --proposals K`` and
  :class:`paint_rl.painter.agents.PolicyAgent`.
* :class:`SearchCloneLoss`: NLL cloning of the searched action into the actor (TorchRL's
  ``BCLoss`` through :class:`~paint_rl.learn.losses.ClampedBCLoss`) plus the critic's regression on
  returns (:class:`~paint_rl.learn.losses.ValueRegressionLoss`); outputs ``loss_bc`` and ``loss_value``.
* :func:`paint_rl.train.search.search_phase`: the training phase over the trainer's :class:`~paint_rl.train.ppo.TrainState`
  (collector iterations, GAE value targets, a replay buffer of recent states, minibatch updates),
  composable with the SSL and PPO phases (``algo=search``, :func:`paint_rl.train.schemes.run_search`).
"""

from __future__ import annotations

import logging

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule

from paint_rl.envs.greedy import _candidate_deltas, _uses_default_composite
from paint_rl.envs.observation import build_observation
from paint_rl.envs.sim import MIN_INITIAL_LOSS, ActionDecoder, l2_loss
from paint_rl.learn.losses import ClampedBCLoss, ValueRegressionLoss
from paint_rl.learn.models import squash
from paint_rl.render.brushes import Brush, get_brush

log = logging.getLogger(__name__)

__all__ = [
    "SearchCloneLoss",
    "SearchPolicy",
    "actor_params",
    "actor_proposals",
    "best_of",
    "cell_choice_loss",
    "decoder_for",
    "mixture_proposals",
    "near_best",
    "params_proposals",
    "policy_proposals",
    "retry_losing",
    "SAMPLINGS",
    "check_sampling",
    "score_actions",
    "standard_noise",
    "score_proposals",
    "proposal_policy",
]

#: Which colours a candidate is scored with: its own, its least-squares colour, or both (the better).
COLOR_CHOICES = ("own", "optimal", "both")


def _params_net(actor) -> tuple[torch.nn.Module, list] | None:
    """The plain network and its output keys behind a probabilistic actor of two modules whose
    first maps ``"observation"`` alone to the distribution's parameters (the project's actors);
    ``None`` for any other actor."""
    from tensordict.nn import TensorDictModule

    modules = getattr(actor, "module", None)
    if not isinstance(modules, torch.nn.ModuleList) or len(modules) != 2:
        return None
    first = modules[0]
    if type(first) is not TensorDictModule or list(first.in_keys) != ["observation"]:
        return None
    return first.module, list(first.out_keys)


@torch.no_grad()
def actor_params(actor, observation: Tensor) -> TensorDict:
    """The actor's distribution parameters (``loc``, ``scale``; ``logits`` for the spatial actor) on
    a batch of observations, without building its distribution. For the project's actors the
    parameter network is called directly, without a TensorDict around each layer (at the painter's
    batch sizes of a few windows, a fifth of the call); any other TorchRL probabilistic actor
    through ``get_dist_params``."""
    batch = observation.shape[:1]
    direct = _params_net(actor)
    if direct is not None:
        net, keys = direct
        out = net(observation)
        out = (out,) if isinstance(out, Tensor) else tuple(out)
        if len(out) == len(keys):
            return TensorDict(dict(zip(keys, out, strict=True)), batch_size=batch, device=observation.device)
    td = TensorDict({"observation": observation}, batch_size=batch, device=observation.device)
    if hasattr(actor, "get_dist_params"):
        return actor.get_dist_params(td)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return actor(td)


def policy_loc_scale(actor, observation: Tensor) -> tuple[Tensor, Tensor]:
    """``loc`` and ``scale`` ``(B, 6)`` of the actor's Gaussian (pre-tanh) on a batch of observations."""
    td = actor_params(actor, observation)
    return td["loc"], td["scale"]


#: How the ``K - 1`` samples of a proposal set are drawn: ``"iid"``, independently; ``"orthogonal"``,
#: in antithetic pairs ``(z, -z)`` along orthonormal directions of the standardised space (each
#: sample still a standard normal draw, the set spread evenly around the mean).
SAMPLINGS = ("iid", "orthogonal")


def check_sampling(sampling: str) -> str:
    """``sampling`` if it is one of :data:`SAMPLINGS`, else ``ValueError``."""
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
    return sampling


def standard_noise(
    rows: int,
    m: int,
    dim: int,
    generator: torch.Generator | None = None,
    *,
    sampling: str = "iid",
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> Tensor:
    """``(rows, m, dim)`` standard normal draws, ``m`` per row.

    ``sampling="orthogonal"``: per row, ``ceil(m / 2)`` directions, orthonormal in blocks of at most
    ``dim`` (the Q of a Gaussian matrix's QR), each scaled by its own chi-distributed radius (the
    norm of a ``dim``-dimensional standard normal draw) and taken with its negation; the last
    negation is dropped where ``m`` is odd. Each draw is marginally ``N(0, I)``; together they
    cover the directions around the mean more evenly than independent draws.
    """
    check_sampling(sampling)
    kw = dict(generator=generator, device=device, dtype=dtype)
    if sampling == "iid" or m == 0:
        return torch.randn((rows, m, dim), **kw)
    half = (m + 1) // 2
    blocks = []
    for start in range(0, half, dim):
        width = min(dim, half - start)
        q, r = torch.linalg.qr(torch.randn((rows, dim, width), **kw))  # q: (rows, dim, width)
        sign = torch.diagonal(r, dim1=-2, dim2=-1).sign()
        q = q * torch.where(sign == 0, 1.0, sign).unsqueeze(-2)  # uniform directions (Haar), not QR's signs
        blocks.append(q.transpose(1, 2))
    radius = torch.randn((rows, half, dim), **kw).norm(dim=-1, keepdim=True)
    z = torch.cat(blocks, dim=1) * radius
    return torch.cat([z, -z], dim=1)[:, :m]


def policy_proposals(
    loc: Tensor,
    scale: Tensor,
    k: int,
    generator: torch.Generator | None = None,
    *,
    temperature: float = 1.0,
    sampling: str = "iid",
) -> Tensor:
    """``(B, k, 6)`` actions: the mean (candidate 0) and ``k - 1`` samples of ``N(loc, (t * scale)^2)``
    squashed into ``[0, 1]``, drawn as ``sampling`` says (:func:`standard_noise`); the mean is the
    actor's deterministic action."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    b, a = loc.shape
    pre = loc.unsqueeze(1).expand(b, k, a).clone()
    if k > 1:
        noise = standard_noise(b, k - 1, a, generator, sampling=sampling, device=loc.device, dtype=loc.dtype)
        pre[:, 1:] += float(temperature) * scale.unsqueeze(1) * noise
    return squash(pre)


def mixture_proposals(
    logits: Tensor,
    loc: Tensor,
    scale: Tensor,
    k: int,
    generator: torch.Generator | None = None,
    *,
    temperature: float = 1.0,
    sampling: str = "iid",
    pick: Tensor | None = None,
) -> Tensor:
    """``(B, k, 6)`` actions of a :class:`~paint_rl.learn.spatial.SpatialMixture` (``logits (B, G)``,
    ``loc``, ``scale (B, G, 6)``, optionally ``pick (B, G)``): its deterministic action (the mean of
    the most likely cell, or of the highest ``pick`` score) first, then ``k - 1`` samples: a cell
    drawn by its probability, a stroke from its Gaussian with the scale times ``temperature`` (its
    noise drawn as ``sampling`` says, :func:`standard_noise`)."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    b, g, a = loc.shape
    cells = (logits if pick is None else pick).argmax(-1, keepdim=True)
    if k > 1:
        drawn = torch.multinomial(torch.softmax(logits, -1), k - 1, replacement=True, generator=generator)
        cells = torch.cat([cells, drawn], 1)
    index = cells.unsqueeze(-1).expand(b, k, a)
    pre = loc.gather(1, index)
    if k > 1:
        noise = standard_noise(b, k - 1, a, generator, sampling=sampling, device=loc.device, dtype=loc.dtype)
        pre[:, 1:] += float(temperature) * scale.gather(1, index[:, 1:]) * noise
    return squash(pre)


@torch.no_grad()
def actor_proposals(
    actor,
    observation: Tensor,
    k: int,
    generator: torch.Generator | None = None,
    *,
    temperature: float = 1.0,
    sampling: str = "iid",
) -> Tensor:
    """``(B, k, 6)`` proposals of any of the project's actors on a batch of observations: the
    deterministic action first (:func:`policy_proposals` for the Gaussian actor,
    :func:`mixture_proposals` for the spatial one, told apart by its ``logits`` output)."""
    params = actor_params(actor, observation)
    return params_proposals(params, k, generator, temperature=temperature, sampling=sampling)


def params_proposals(
    params: TensorDictBase,
    k: int,
    generator: torch.Generator | None = None,
    *,
    temperature: float = 1.0,
    sampling: str = "iid",
) -> Tensor:
    """:func:`actor_proposals` from the actor's outputs ``params`` (``loc``, ``scale`` and, for the
    spatial actor, ``logits``), already computed: a retry draws again without another network pass."""
    kw = dict(temperature=temperature, sampling=sampling)
    if "logits" in params:
        pick = params.get("pick", None)
        return mixture_proposals(
            params["logits"], params["loc"], params["scale"], k, generator, pick=pick, **kw
        )
    return policy_proposals(params["loc"], params["scale"], k, generator, **kw)


@torch.no_grad()
def score_proposals(
    params: TensorDictBase,
    canvas: Tensor,
    target: Tensor,
    position: Tensor,
    k: int,
    decoder: ActionDecoder,
    *,
    generator: torch.Generator | None = None,
    temperature: float = 1.0,
    sampling: str = "iid",
    fresh: bool = False,
    uniform: int = 0,
    brush: Brush | str | None = None,
    alpha: float = 1.0,
    colors: str = "both",
) -> tuple[Tensor, Tensor, Tensor]:
    """Draw ``k`` proposals from the actor's outputs ``params`` (:func:`params_proposals`: the mean
    first; ``fresh=True``: ``k`` samples without the mean, for a retry; ``sampling``:
    :func:`standard_noise`), append ``uniform`` uniform random strokes and score them all
    (:func:`score_actions`).

    Returns ``gains`` ``(B, k')``, the scored actions (in their chosen colours) and the candidates
    as drawn, both ``(B, k', 6)``.
    """
    cand = params_proposals(params, k + int(fresh), generator, temperature=temperature, sampling=sampling)
    cand = cand[:, int(fresh) :]
    if uniform:
        shape = (cand.shape[0], int(uniform), cand.shape[-1])
        extra = torch.rand(shape, generator=generator, device=cand.device, dtype=cand.dtype)
        cand = torch.cat([cand, extra], dim=1)
    gains, scored = score_actions(
        canvas, target, position, cand, decoder, brush=brush, alpha=alpha, colors=colors
    )
    return gains, scored, cand


@torch.no_grad()
def score_actions(
    canvas: Tensor,
    target: Tensor,
    position: Tensor,
    actions: Tensor,
    decoder: ActionDecoder,
    *,
    brush: Brush | str | None = None,
    alpha: float = 1.0,
    colors: str = "both",
    chunk: int = 8192,
) -> tuple[Tensor, Tensor]:
    """The exact one-step loss decrease of ``k`` candidate actions per canvas.

    Args:
        canvas, target: ``(B, 3, S, S)`` in [0, 1].
        position: ``(B, 2)`` brush positions.
        actions: ``(B, k, 6)`` candidates in [0, 1].
        decoder: the env's :class:`~paint_rl.envs.sim.ActionDecoder`.
        brush, alpha: the env's brush and opacity.
        colors: ``"own"`` (the candidate's colour), ``"optimal"`` (its least-squares colour under
            its coverage) or ``"both"`` (whichever lowers the loss more).
        chunk: at most this many candidates are held in memory at once.

    Returns:
        ``gains`` ``(B, k)``: the decrease of :func:`~paint_rl.envs.sim.l2_loss` (positive is better),
        and ``actions`` ``(B, k, 6)`` with the chosen colours.
    """
    if colors not in COLOR_CHOICES:
        raise ValueError(f"colors must be one of {COLOR_CHOICES}, got {colors!r}")
    brush = get_brush(brush)
    b, k, _ = actions.shape
    _, c, h, w = canvas.shape
    dev, dtype = canvas.device, canvas.dtype
    out = actions.clone()
    gains = torch.empty((b, k), device=dev, dtype=dtype)
    rows = torch.arange(h, device=dev, dtype=dtype).view(1, h, 1)
    cols = torch.arange(w, device=dev, dtype=dtype).view(1, 1, w)
    fast = _uses_default_composite(brush)
    norm = float(c * h * w)  # l2_loss is the mean over channels and pixels
    step = max(1, chunk // k)
    for lo in range(0, b, step):
        hi = min(b, lo + step)
        n = hi - lo
        cand = out[lo:hi]
        pos = position[lo:hi].repeat_interleave(k, 0)
        p0, p1, width, _ = decoder(pos, cand.reshape(-1, 6), extent=h)
        cover = brush.coverage(p0, p1, width, rows, cols).view(n, k, h, w)
        variants = []
        for optimal in (False,) if colors == "own" else (True,) if colors == "optimal" else (False, True):
            mask = torch.full((k,), optimal, dtype=torch.bool, device=dev)
            delta, col = _candidate_deltas(canvas[lo:hi], target[lo:hi], cover, cand[..., 3:6], mask, alpha)
            if not fast:  # a brush with its own compositing: paint every candidate
                x = canvas[lo:hi].repeat_interleave(k, 0)
                t = target[lo:hi].repeat_interleave(k, 0)
                new = brush.composite(x, cover.view(n * k, h, w), col.reshape(-1, 3), alpha)
                delta = (l2_loss(new, t) - l2_loss(x, t)).view(n, k) * norm
            variants.append((delta, col))
        delta, col = variants[0]
        if len(variants) == 2:
            better = variants[1][0] < delta
            delta = torch.where(better, variants[1][0], delta)
            col = torch.where(better.unsqueeze(-1), variants[1][1], col)
        gains[lo:hi] = -delta / norm
        out[lo:hi, :, 3:6] = col
    return gains, out


@torch.no_grad()
def next_state_values(
    critic,
    canvas: Tensor,
    target: Tensor,
    position: Tensor,
    actions: Tensor,
    decoder: ActionDecoder,
    *,
    brush: Brush | str | None = None,
    alpha: float = 1.0,
    layout: str = "stacked",
    size: int = 41,
    chunk: int = 1024,
) -> Tensor:
    """The critic's value ``(B, k)`` of the state after each candidate stroke (rendered exactly)."""
    from paint_rl.render.raster import render_strokes

    b, k, _ = actions.shape
    values = torch.empty((b, k), device=canvas.device, dtype=canvas.dtype)
    flat = actions.reshape(b * k, 6)
    for lo in range(0, b * k, chunk):
        hi = min(b * k, lo + chunk)
        rows = torch.arange(lo, hi, device=canvas.device) // k
        p0, p1, width, color = decoder(position[rows], flat[lo:hi], extent=canvas.shape[-1])
        new = render_strokes(canvas[rows], p0, p1, width, color, alpha, brush=get_brush(brush))
        obs = build_observation(new, target[rows], p1, size=size, layout=layout)
        td = TensorDict({"observation": obs}, batch_size=[hi - lo], device=obs.device)
        values.view(-1)[lo:hi] = critic(td)["state_value"].reshape(-1)
    return values


def best_of(scores: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
    """The best candidate ``(B, 6)`` of each row and its index ``(B,)``."""
    index = scores.argmax(1)
    return actions.gather(1, index.view(-1, 1, 1).expand(-1, 1, actions.shape[-1]))[:, 0], index


def near_best(scores: Tensor, actions: Tensor, mean: Tensor, near: float) -> tuple[Tensor, Tensor]:
    """Among each row's candidates that score within ``near * |best|`` of its best, the one whose
    stroke geometry (``dh, dw, width``) is nearest to ``mean`` ``(B, 6)``; ``near = 0`` is
    :func:`best_of`.

    A deterministic policy cloned on the single best stroke is pulled towards targets that jump
    between equally good strokes, and its mean lands between them; preferring, among the nearly
    best, the stroke closest to what the policy already does keeps the targets on one of them.
    """
    if near < 0:
        raise ValueError(f"near must be >= 0, got {near}")
    if near == 0:
        return best_of(scores, actions)
    best = scores.max(1, keepdim=True).values
    eligible = scores >= best - near * best.abs()
    dist = (actions[..., :3] - mean[:, None, :3]).square().sum(-1)
    index = torch.where(eligible, dist, torch.full_like(dist, float("inf"))).argmin(1)
    return actions.gather(1, index.view(-1, 1, 1).expand(-1, 1, actions.shape[-1]))[:, 0], index


def retry_losing(best: Tensor, best_gain: Tensor, draw, retries: int) -> tuple[Tensor, Tensor, int]:
    """Search again where the best candidate does not lower the loss.

    Rows whose ``best_gain`` ``(B,)`` is ``<= 0`` get fresh candidates from ``draw(rows)`` (a long
    index ``(n,)`` -> their ``gains (n, k)`` and scored ``actions (n, k, 6)``), up to ``retries``
    more times; each row keeps its best candidate over all its tries. Near the end of an episode the
    policy's proposals often all lose while a fresh draw holds a small stroke that still gains; in
    the benchmarks a losing stroke ends the episode, in the painter it makes the window worse.

    Returns the best actions ``(B, 6)``, their gains ``(B,)`` and how many candidates were scored
    again.
    """
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    best, best_gain, extra = best.clone(), best_gain.clone(), 0
    for _ in range(int(retries)):
        rows = (best_gain <= 0).nonzero()[:, 0]
        if rows.numel() == 0:
            break
        gains, actions = draw(rows)
        extra += gains.numel()
        action, index = best_of(gains, actions)
        gain = gains.gather(1, index[:, None])[:, 0]
        better = gain > best_gain[rows]
        best[rows[better]] = action[better]
        best_gain[rows[better]] = gain[better]
    return best, best_gain, extra


class SearchPolicy(TensorDictModuleBase):
    """Proposals of the actor (plus uniform ones) scored by the exact renderer; the best is searched.

    Reads ``observation``, ``canvas``, ``target``, ``position`` (and ``initial_loss`` when the critic
    is used); writes ``action`` (the executed stroke), ``search_action`` (the best candidate),
    ``search_gain`` and ``mean_gain`` ``(B, 1)`` (the one-step loss decrease of the best candidate
    and of the policy's mean action, in its own colour).

    Args:
        actor: the ProbabilisticActor (reads ``"observation"``, writes ``loc``/``scale``).
        decoder: the env's action decoder.
        proposals: strokes from the actor per state (its mean included).
        uniform: uniform random strokes added per state (exploration beyond the policy).
        explore: fraction of the states (per row and step, seeded) that execute the searched
            action; the others execute the policy's mean (own colour). ``1``: always the searched one.
        colors: see :func:`score_actions`.
        temperature: multiplies the actor's scale for the sampled proposals.
        sampling: how the proposals' samples are drawn (:func:`standard_noise`: ``"iid"`` or
            ``"orthogonal"``).
        near: the searched stroke is, among the candidates scoring within ``near * |best|`` of
            the best, the one nearest the policy's mean (:func:`near_best`); 0: the best.
        critic, value_weight, gamma: score = reward + ``value_weight * gamma * V(next)`` (reward =
            gain / initial loss) when ``value_weight > 0`` and a critic is given; otherwise the gain.
        retries: where no candidate lowers the loss, score ``proposals`` fresh samples of the
            actor (and ``uniform`` fresh uniform strokes) again, up to this many times
            (:func:`retry_losing`); needs the plain best (``near = 0``, no critic value).
        brush, alpha, layout, size: the env's stroke and observation settings.
        seed: seed of the policy's own ``torch.Generator``.
        report_mean: score the policy's mean action in its own colour for ``mean_gain`` (one more
            scoring pass; otherwise ``mean_gain`` is the mean's score in the searched colours).
    """

    def __init__(
        self,
        actor,
        decoder: ActionDecoder,
        *,
        proposals: int = 16,
        uniform: int = 16,
        explore: float = 0.5,
        colors: str = "both",
        temperature: float = 1.0,
        sampling: str = "iid",
        near: float = 0.0,
        critic=None,
        value_weight: float = 0.0,
        gamma: float = 0.99,
        retries: int = 0,
        brush: Brush | str | None = None,
        alpha: float = 1.0,
        layout: str = "stacked",
        size: int = 41,
        seed: int = 0,
        device: torch.device | str = "cpu",
        report_mean: bool = True,
    ):
        super().__init__()
        if proposals < 1 or uniform < 0:
            raise ValueError(f"need proposals >= 1 and uniform >= 0, got {proposals} and {uniform}")
        if not 0.0 <= explore <= 1.0:
            raise ValueError(f"explore must lie in [0, 1], got {explore}")
        if colors not in COLOR_CHOICES:
            raise ValueError(f"colors must be one of {COLOR_CHOICES}, got {colors!r}")
        self.actor, self.critic, self.decoder = actor, critic, decoder
        self.proposals, self.uniform, self.explore = int(proposals), int(uniform), float(explore)
        if near < 0:
            raise ValueError(f"near must be >= 0, got {near}")
        self.colors, self.temperature, self.near = colors, float(temperature), float(near)
        self.sampling = check_sampling(sampling)
        self.value_weight, self.gamma = float(value_weight), float(gamma)
        if int(retries) < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        if retries and (self.near > 0 or (self.value_weight > 0 and critic is not None)):
            raise ValueError("retries search again for the plain best: they need near=0 and no critic value")
        self.retries = int(retries)
        #: candidates scored per searched state so far (first tries and retries), and states
        self.scored, self.states = 0, 0
        self.brush, self.alpha = get_brush(brush), float(alpha)
        self.layout, self.size = layout, int(size)
        self.report_mean = bool(report_mean)
        self.generator = torch.Generator(device=device).manual_seed(int(seed))
        self.in_keys = ["observation", "canvas", "target", "position"]
        self.out_keys = ["action", "search_action", "search_gain", "mean_gain"]

    @classmethod
    def from_env(cls, actor, env, **kwargs) -> SearchPolicy:
        """A search over ``env``'s decoder, brush, opacity and device (a ``make_env`` env)."""
        base = getattr(env, "base_env", env)
        kwargs.setdefault("brush", base.brush)
        kwargs.setdefault("alpha", base.alpha)
        kwargs.setdefault("device", base.device)
        return cls(actor, base.decoder, **kwargs)

    @torch.no_grad()
    def search(self, td: TensorDictBase) -> dict[str, Tensor]:
        """The search on a flat batch ``td``: the ``best`` and ``mean`` actions and their gains."""
        obs, canvas, target, position = (td.get(key) for key in self.in_keys)
        params = actor_params(self.actor, obs)
        gains, scored, cand = self._draw(params, canvas, target, position)
        mean = cand[:, 0].clone()
        self.scored += gains.numel()
        self.states += gains.shape[0]
        mean_gain = gains[:, 0]
        if self.report_mean and self.colors != "own":
            # the mean action in its own colour, as the deterministic policy paints it
            mean_gain = score_actions(
                canvas,
                target,
                position,
                mean[:, None],
                self.decoder,
                brush=self.brush,
                alpha=self.alpha,
                colors="own",
            )[0][:, 0]
        score = gains
        if self.value_weight > 0 and self.critic is not None:
            initial = td.get("initial_loss").reshape(-1, 1).clamp_min(MIN_INITIAL_LOSS)
            values = next_state_values(
                self.critic,
                canvas,
                target,
                position,
                scored,
                self.decoder,
                brush=self.brush,
                alpha=self.alpha,
                layout=self.layout,
                size=self.size,
            )
            score = gains / initial + self.value_weight * self.gamma * values
        best, index = near_best(score, scored, mean, self.near)
        best_gain = gains.gather(1, index[:, None])[:, 0]
        if self.retries:
            redraw = lambda rows: self._redraw(td, params, rows)  # noqa: E731
            best, best_gain, extra = retry_losing(best, best_gain, redraw, self.retries)
            self.scored += extra
        return {"best": best, "mean": mean, "best_gain": best_gain, "mean_gain": mean_gain}

    def _draw(self, params, canvas, target, position, fresh: bool = False) -> tuple[Tensor, Tensor, Tensor]:
        """This search's candidates on a batch, scored (:func:`score_proposals`)."""
        return score_proposals(
            params,
            canvas,
            target,
            position,
            self.proposals,
            self.decoder,
            generator=self.generator,
            temperature=self.temperature,
            sampling=self.sampling,
            fresh=fresh,
            uniform=self.uniform,
            brush=self.brush,
            alpha=self.alpha,
            colors=self.colors,
        )

    def _redraw(self, td: TensorDictBase, params: TensorDictBase, rows: Tensor) -> tuple[Tensor, Tensor]:
        """Fresh candidates for ``rows`` of ``td`` (samples only: the mean was scored), scored."""
        canvas, target, position = (td.get(key)[rows] for key in self.in_keys[1:])
        return self._draw(params[rows], canvas, target, position, fresh=True)[:2]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        flat = tensordict.reshape(-1)
        out = self.search(flat)
        best, mean = out["best"], out["mean"]
        if self.explore >= 1.0:
            action = best
        elif self.explore <= 0.0:
            action = mean
        else:
            u = torch.rand(best.shape[:1], generator=self.generator, device=best.device)
            action = torch.where((u < self.explore).unsqueeze(-1), best, mean)
        tensordict.set("action", action.reshape(*batch, 6))
        tensordict.set("search_action", best.reshape(*batch, 6))
        tensordict.set("search_gain", out["best_gain"].reshape(*batch, 1))
        tensordict.set("mean_gain", out["mean_gain"].reshape(*batch, 1))
        return tensordict


class SearchCloneLoss(LossModule):
    """Clone the searched action into the actor and regress the critic on returns.

    ``loss_bc``: :class:`~paint_rl.learn.losses.ClampedBCLoss` (TorchRL's ``BCLoss``; NLL of the actor's
    TanhNormal, or MSE of its deterministic action) with the demonstrated action read from
    ``action_key`` (``"search_action"``); ``loss_value``: :class:`~paint_rl.learn.losses.ValueRegressionLoss`
    on ``"value_target"`` (e.g. GAE's), weighted by ``value_coef``. Both are scalars.

    With ``gain`` (a :class:`~paint_rl.learn.gain.GainAscentLoss` on the same actor) the output also
    holds its ``loss_gain`` and ``lose_share``, and all terms come from **one** pass of the actor:
    the cloning term is then computed here from the actor's distribution (the same clamp, NLL or MSE,
    and mean as ``ClampedBCLoss``), the gain term from that distribution's deterministic action.
    TorchRL's ``BCLoss`` runs the actor twice on the NLL path (a forward, then ``get_dist``) and
    the gain term a third time; the values and gradients are the same (``tests/test_gain.py``).
    """

    out_keys = ["loss_bc", "loss_value"]

    def __init__(
        self,
        actor_network,
        critic_network=None,
        *,
        kind: str = "nll",
        value_coef: float = 1.0,
        action_key: str = "search_action",
        gain=None,
        cell_weight: float = 0.0,
        cell_temperature: float = 0.0,
    ):
        super().__init__()
        self.bc = ClampedBCLoss(actor_network, kind=kind)
        self.action_key = action_key
        self.value = None if critic_network is None else ValueRegressionLoss(critic_network, coef=value_coef)
        if gain is not None and gain.actor is not actor_network:
            raise ValueError("the gain-ascent loss must differentiate the same actor as the cloning loss")
        self.gain = gain
        if not float(cell_weight) >= 0:
            raise ValueError(f"cell_weight must be >= 0, got {cell_weight}")
        if cell_weight and gain is None:
            raise ValueError(
                "the cell choice scores the cells' strokes on the replayed canvases, which the buffer "
                "keeps for gain ascent only: it needs a gain-ascent loss (gain=...)"
            )
        self.cell_weight = float(cell_weight)
        if not float(cell_temperature) >= 0:
            raise ValueError(f"cell_temperature must be >= 0, got {cell_temperature}")
        self.cell_temperature = float(cell_temperature)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.gain is None:
            # the demonstrated action goes in at "action", where BCLoss also reads the actor's prediction
            demo = tensordict.exclude("action", "loc", "scale", "sample_log_prob", "action_log_prob")
            demo.set("action", tensordict.get(self.action_key))
            out = TensorDict({"loss_bc": self.bc(demo)["loss_bc"]})
        else:
            out = self._one_pass(tensordict)
        if self.value is not None:
            out.set("loss_value", self.value(tensordict)["loss_value"])
        return out

    def _one_pass(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Cloning and gain terms from a single actor pass (see the class docstring)."""
        obs = tensordict.get("observation")
        dist = self.bc.actor_network.get_dist(TensorDict({"observation": obs}, batch_size=obs.shape[:1]))
        demo = tensordict.get(self.action_key).clamp(self.bc.eps, 1.0 - self.bc.eps)
        action = dist.deterministic_sample
        if self.bc.kind == "nll":
            loss_bc = -dist.log_prob(demo).mean()
        else:
            loss_bc = torch.nn.functional.mse_loss(action, demo)
        gain = self.gain.of_action(action, tensordict)
        out = TensorDict(
            {"loss_bc": loss_bc, "loss_gain": gain["loss_gain"], "lose_share": gain["lose_share"]}
        )
        if self.cell_weight:
            loss_cell, agree = self._cell_choice(dist, tensordict)
            out.update({"loss_cell": self.cell_weight * loss_cell, "cell_agree": agree})
        return out

    def _cell_choice(self, dist, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Cross-entropy of the scores that choose the deterministic action's cell (the selection
        head's ``pick`` where the actor has one, else the mixture's cell logits) against the cells'
        gains: each cell's mean stroke scored exactly in its own colour on the replayed state. The
        target is the best cell (``cell_temperature=0``) or, with ``t > 0``, the softmax of the
        gains standardised over the state's cells, divided by ``t`` (cells that gain nearly as much
        as the best share its weight). Also the share of states whose chosen cell is the best.

        The deterministic action is the mean of the chosen cell (``SpatialMixture.chosen``); among
        the 81 cells' means there is usually a far better stroke than that one (``bench/cell_choice.py``
        on validation patches), and this term teaches the scores to point at it. On the cell logits,
        in six runs, it did not lift the deterministic policy's validation scores (``docs/search.md``)."""
        if not hasattr(dist, "logits") or dist.loc.dim() != 3:
            raise ValueError(
                "the cell choice needs the spatial mixture actor (model=spatial or spatial_prior)"
            )
        with torch.no_grad():
            gains, _ = score_actions(
                tensordict.get("canvas"),
                tensordict.get("target"),
                tensordict.get("position"),
                squash(dist.loc.detach()),
                self.gain.decoder,
                alpha=self.gain.alpha,
                colors="own",
            )
            agree = (dist.chosen == gains.argmax(-1)).float().mean()
        scores = dist.logits if getattr(dist, "pick", None) is None else dist.pick
        return cell_choice_loss(scores, gains, self.cell_temperature), agree


def cell_choice_loss(scores: Tensor, gains: Tensor, temperature: float = 0.0) -> Tensor:
    """Cross-entropy of cell ``scores`` ``(B, G)`` against the cells' ``gains`` ``(B, G)``: the best
    cell (``temperature=0``), or the softmax of the gains standardised over each row's cells,
    divided by ``temperature`` (:class:`SearchCloneLoss`'s cell term, ``bench/pick_fit.py``)."""
    gains = gains.detach()
    if temperature > 0:
        z = (gains - gains.mean(-1, keepdim=True)) / gains.std(-1, keepdim=True).clamp_min(1e-12)
        return torch.nn.functional.cross_entropy(scores, torch.softmax(z / temperature, -1))
    return torch.nn.functional.cross_entropy(scores, gains.argmax(-1))


# ---------------------------------------------------------------------- the training phase
def decoder_for(canvas_size: int, env_kwargs: dict | None = None) -> ActionDecoder:
    """The env's action decoder for canvases of ``canvas_size`` and the env's stroke options
    (``max_move``, default half the canvas; ``width_range``, default 1 to 12)."""
    kw = env_kwargs or {}
    max_move = kw.get("max_move")
    return ActionDecoder(
        canvas_size,
        canvas_size // 2 if max_move is None else max_move,
        tuple(kw.get("width_range", (1.0, 12.0))),
    )


def proposal_policy(
    actor,
    proposals: int,
    *,
    canvas_size: int = 41,
    env_kwargs: dict | None = None,
    layout: str = "stacked",
    size: int = 41,
    seed: int = 0,
    device: torch.device | str = "cpu",
    colors: str = "optimal",
    temperature: float = 1.0,
    sampling: str = "iid",
    retries: int = 0,
    critic=None,
    value_weight: float = 0.0,
    gamma: float = 0.99,
):
    """The run-time learned search as an env policy: the best of ``proposals`` strokes of the actor
    (its mean included, the others drawn with its scale times ``temperature``, as ``sampling``
    says: :func:`standard_noise`), scored exactly (by default each in its least-squares colour,
    which never fits worse than its own with the default compositing); where none lowers the loss, ``proposals`` fresh samples are scored again, up to
    ``retries`` times (:func:`retry_losing`). ``proposals=1`` returns ``actor`` itself (the
    deterministic policy, its own colours; retries search among proposals, so they apply to
    ``proposals > 1`` only, as in :class:`~paint_rl.painter.agents.PolicyAgent`).

    With a ``critic`` and ``value_weight > 0`` the proposals are ranked by their reward plus
    ``value_weight * gamma`` times the critic's value of the state each leaves (a one-stroke
    lookahead, without retries; measured to rank worse than the gain alone, ``docs/search.md``)."""
    if proposals < 1:
        raise ValueError(f"proposals must be >= 1, got {proposals}")
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    if proposals == 1:
        return actor
    kw = dict(env_kwargs or {})
    return SearchPolicy(
        actor,
        decoder_for(canvas_size, kw),
        proposals=proposals,
        uniform=0,
        explore=1.0,
        colors=colors,
        temperature=temperature,
        sampling=sampling,
        retries=retries,
        critic=critic,
        value_weight=value_weight,
        gamma=gamma,
        report_mean=False,
        brush=kw.get("brush"),
        alpha=float(kw.get("alpha", 1.0)),
        layout=layout,
        size=size,
        seed=seed,
        device=device,
    )
