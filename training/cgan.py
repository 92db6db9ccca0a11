"""The conditional WGAN-GP of the paper: train, generate, evaluate, and load the shipped generator.

One file, read top to bottom (CleanRL style):

1. configs        -- typed dataclasses, one docstring per field; named configs ``quick`` (the
                     default, shipped) and ``paper`` (Table II), plus ``quick-paper`` (the
                     ``quick`` budget with the paper's losses only, for the side-by-side figures).
2. networks       -- Generator G(z, p_g) -> motion, Critic D(motion, p_g) -> scalar (no batch norm).
3. torch simulator -- a differentiable re-implementation of the analytic backend (the paper's
                     contact rule) used by the optional consistency term (not in the paper).
4. losses         -- the paper's cWGAN-GP losses, exactly.
5. training loop  -- checkpoints (atomic), resume, loss CSV/PNG, NaN/explosion guard.
6. the Python API -- :data:`DEFAULT_CHECKPOINT`, :func:`load_generator` (used by the search).
7. generate / evaluate and the command line (``throwing train|generate|evaluate``).

Shapes: N motions, d latent dimensions, J primitives, K sample times; a motion is
``theta_init`` (N, 3) plus ``weights`` (N, 3, J), flattened to x (N, 3 + 3 J) = (N, 33).

Normalisation: every motion dimension is mapped to [-1, 1] with the per-dimension min/max
of the training set (u = 2 (x - lo) / (hi - lo) - 1) and the condition p_g with the spec's
target range. The generator's last layer is tanh, so generated motions always lie inside
the dataset's box. lo/hi travel with the checkpoint. The critic sees u; the gradient
penalty is taken with respect to u (a fixed per-dimension rescaling of the motion x).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from . import runs
from .generators import Generator, pick_device
from .run_config import RunConfig
from .sample_terms import landing_terms, ramp
from .train_data import EpochBatches, load_training_data

FAMILY = "cwgan-gp"
CHECKPOINT_FORMAT = 1


# ====================================================================== 1. configs
@dataclass(frozen=True)
class TrainConfig(RunConfig):
    """Hyperparameters of one training run (all of them, with ``seed``, ``checkpoint_every`` and
    ``explode_threshold`` from :class:`training.run_config.RunConfig`; stored in RUN_DIR/config.json)."""

    name: str = "quick"
    """Name of the config (``quick``, ``paper``, ``quick-paper``)."""
    latent_dim: int = 8
    """d, the dimension of z ~ U[-1, 1]^d (not given in the paper). 8 is enough for visibly
    different throws per target and small enough for the CMA-ES latent search."""
    hidden: int = 256
    """Width of every hidden layer of G and D."""
    depth: int = 3
    """Number of hidden layers of G and D (LeakyReLU 0.2; no batch normalisation)."""
    epochs: float = 1000.0
    """Passes over the training set by the critic's real batches (one per critic update).
    Generator steps = floor(epochs * N / batch_size / n_critic)."""
    batch_size: int = 1024
    """Real (and fake) samples per critic / generator update (paper: 1024)."""
    lr: float = 1e-5
    """Adam learning rate alpha of both networks (paper: 1e-5)."""
    beta1: float = 0.0
    """Adam beta1 (paper: 0)."""
    beta2: float = 0.5
    """Adam beta2 (paper: 0.5)."""
    gp_lambda: float = 10.0
    """lambda, the weight of the gradient penalty (paper: 10)."""
    n_critic: int = 5
    """Critic updates per generator update (not in the paper; 5 as in Gulrajani et al.)."""
    consistency_weight: float = 0.0
    """Variant beyond the paper (0 = the paper's losses): weight of E[|x_land(G(z, c)) - c|]
    [per metre] in L_G, x_land from the differentiable re-implementation of the analytic
    simulator at the release sample (the release index itself is not differentiated),
    averaged over the generated throws that hold the ball at t = 0 and release it."""
    validity_weight: float = 0.0
    """Variant beyond the paper (0 = off): weight of hinge penalties in L_G on leaving the
    Table I limits, losing contact at t = 0, or never releasing the ball."""
    validity_slack: float = 0.02
    """Safety margin of those hinges, as a fraction of each limit's range."""
    consistency_slack: float = 0.0
    """Hinge slack of the consistency term, as a fraction of the target: only the part of
    |x_land - c| above slack * c is penalised (0 = plain absolute error). With a slack the term
    stops pulling every throw towards the easiest (most accurate) mode once it lands close
    enough, which keeps the rare modes (e.g. the slow, compact throws of situation l2)."""
    consistency_normalise: bool = False
    """Divide each throw's (hinged) landing error by the norm of the landing's gradient with respect
    to the normalised motion (not differentiated): the penalty becomes the distance to the
    consistent-motion manifold in motion space, so throws whose landing is more sensitive to the
    motion are not pushed harder (and the generator does not drift away from them)."""
    consistency_warmup: float = 0.2
    """The consistency weight ramps up linearly from 0 over this fraction of the steps, so the
    adversarial term first pulls G onto the data."""
    consistency_start: float = 0.0
    """The consistency weight stays 0 for this fraction of the steps (pure cWGAN-GP, plus the
    validity term) and then ramps up over ``consistency_warmup``: the adversarial phase first
    spreads G over all the data's modes, including the rare ones."""
    pack: int = 1
    """Variant beyond the paper (1 = off): PacGAN (Lin et al. 2018): the critic judges ``pack``
    throws of the same batch at once (their motions and conditions concatenated), which makes
    a generator that drops modes easier to tell from the data; the gradient penalty is taken on
    the packed input. The batch size must be a multiple of it."""
    g_norm: str = "none"
    """Ablation (issue 20): normalisation of G's hidden layers, ``none`` or ``batch`` (batch norm
    before each activation, as in the DCGAN-style generators of the paper's time)."""
    cond_every_layer: bool = False
    """Ablation: concatenate the condition features to the input of every hidden layer of G and of
    the concat critic, not only to the first."""
    critic: str = "concat"
    """Ablation: ``concat`` (the condition is an input of the critic's MLP) or ``projection``
    (Miyato & Koyama 2018: D(u, c) = w . phi(u) + (V e(c)) . phi(u), with e(c) the condition
    features; the continuous analogue of the class-embedding projection)."""
    critic_norm: str = "none"
    """Ablation: normalisation of the critic's hidden layers: ``none``, ``spectral`` (spectral
    normalisation of every linear layer) or ``layer`` (layer norm, which WGAN-GP allows)."""
    cond_encoding: str = "range"
    """Ablation: the condition features e(p_g): ``range`` (the target range mapped to [-1, 1]),
    ``raw`` (metres), ``standardised`` (the training landings' mean and std) or ``fourier``
    (``range`` plus sin / cos of pi 2^k times it, k < fourier_features)."""
    fourier_features: int = 4
    """Frequencies of the ``fourier`` encoding (features 1 + 2 * this)."""
    output: str = "tanh"
    """Ablation: G's output: ``tanh`` into the data's min/max box (the motion is normalised to
    [-1, 1] per dimension), or ``linear`` in standardised units (the motion is normalised by the
    data's mean and std, and G may leave the box)."""
    lr_critic: float | None = None
    """Ablation: the critic's learning rate when it differs from G's (the two-time-scale rule of
    Heusel et al. 2017); None = ``lr``."""
    dataset_size_hint: int | None = None
    """The dataset size this config was designed for (informational; paper: 282,500)."""

    def total_steps(self, n_data: int) -> int:
        """Generator steps on `n_data` throws: floor(epochs * N / batch_size / n_critic), at least 1."""
        return max(1, int(self.epochs * n_data / self.batch_size / self.n_critic))

    def architecture(self, spec: TaskSpec = DEFAULT_SPEC) -> dict:
        """The checkpoint's architecture dict; the ablation keys appear only where they differ from
        the paper-era defaults (so every older checkpoint still reads as what it is)."""
        arch = {"latent_dim": self.latent_dim, "hidden": self.hidden, "depth": self.depth,
                "motion_dim": spec.motion_dim, "activation": "leaky_relu(0.2)", "output": self.output}
        if self.pack > 1:
            arch["pack"] = self.pack
        for key, default in ARCH_DEFAULTS.items():
            value = getattr(self, key)
            if value != default:
                arch[key] = value
        if self.cond_encoding == "fourier":
            arch["fourier_features"] = self.fourier_features
        return arch

    def check(self):
        """One-line UserError for an option value this code does not know (before any work)."""
        for key, allowed in CHOICES.items():
            if getattr(self, key) not in allowed:
                raise UserError(f"config {self.name}: {key} must be one of {', '.join(map(str, allowed))}, "
                                f"got {getattr(self, key)!r}")
        if self.critic == "projection" and self.pack > 1:
            raise UserError(f"config {self.name}: the projection critic does not pack throws (pack 1)")
        if not 1 <= self.fourier_features <= 16:
            raise UserError(f"config {self.name}: fourier_features must be in 1..16")


#: The ablation keys of the architecture and their paper-era values.
ARCH_DEFAULTS = {"g_norm": "none", "cond_every_layer": False, "critic": "concat", "critic_norm": "none",
                 "cond_encoding": "range"}
CHOICES = {"g_norm": ("none", "batch"), "cond_every_layer": (False, True), "critic": ("concat", "projection"),
           "critic_norm": ("none", "spectral", "layer"),
           "cond_encoding": ("range", "raw", "standardised", "fourier"), "output": ("tanh", "linear")}


CONFIGS = {
    # Table II of the paper, losses exactly the paper's.
    "paper": TrainConfig(name="paper", epochs=1000, batch_size=1024, lr=1e-5, beta1=0.0, beta2=0.5,
                         gp_lambda=10.0, dataset_size_hint=282_500),
    # The default: trained in <= 15 min on a 2-core CPU; adds the consistency and validity terms.
    "quick": TrainConfig(name="quick", epochs=60, batch_size=256, lr=2e-4, beta1=0.0, beta2=0.9,
                         gp_lambda=10.0, consistency_weight=20.0, validity_weight=20.0, validity_slack=0.03),
    # Quick with weak consistency / validity terms: keeps the rarer modes of the data (such as the
    # throws that satisfy the paper's l2) at the cost of accuracy (docs/generators.md, "Two shipped cWGAN-GPs: accurate and diverse").
    "diverse": TrainConfig(name="diverse", epochs=60, batch_size=256, lr=2e-4, beta1=0.0, beta2=0.9,
                           gp_lambda=10.0, consistency_weight=5.0, validity_weight=2.0, validity_slack=0.03,
                           consistency_slack=0.02, consistency_warmup=0.5),
    # Same budget and optimiser as quick, the paper's losses only (the side-by-side comparison).
    # Quick with a packed critic (PacGAN, pack 4): an attempt at keeping the rare modes.
    "quick-pac4": TrainConfig(name="quick-pac4", epochs=60, batch_size=256, lr=2e-4, beta1=0.0, beta2=0.9,
                              gp_lambda=10.0, consistency_weight=20.0, validity_weight=20.0, validity_slack=0.03,
                              pack=4),
    "quick-paper": TrainConfig(name="quick-paper", epochs=60, batch_size=256, lr=2e-4, beta1=0.0,
                               beta2=0.9, gp_lambda=10.0),
}

#: The ablation (docs/generators.md, "Ablation: the paper's losses alone"): every
#: variant is ``quick-paper`` (the quick budget, the paper's losses only: no consistency and no
#: validity term) with one choice the paper leaves open changed. ``abl-w2`` is trained on a
#: dataset of the paper's weight range [-2, 2) (``throwing data --recipe paper``).
ABLATION = {
    "abl-base": {},
    "abl-4x512": {"hidden": 512, "depth": 4},
    "abl-bn-g": {"g_norm": "batch"},
    "abl-cond-every": {"cond_every_layer": True},
    "abl-projection": {"critic": "projection"},
    "abl-spectral": {"critic_norm": "spectral"},
    "abl-layernorm": {"critic_norm": "layer"},
    "abl-cond-raw": {"cond_encoding": "raw"},
    "abl-cond-std": {"cond_encoding": "standardised"},
    "abl-fourier": {"cond_encoding": "fourier"},
    "abl-linear-out": {"output": "linear"},
    "abl-table2-opt": {"lr": 1e-5, "beta1": 0.0, "beta2": 0.5},
    "abl-ttur": {"lr": 1e-4, "lr_critic": 4e-4},
    "abl-ncritic1": {"n_critic": 1, "epochs": 12},
    # 28,248 levelled throws (`make data-wide`): the epochs that give the same 2,812 generator steps
    "abl-w2": {"epochs": 127.4},
    # the three changes that helped most alone, together
    "abl-combo": {"g_norm": "batch", "critic": "projection", "cond_every_layer": True},
    # ... and the two-time-scale optimiser, the best optimiser change
    "abl-combo-ttur": {"g_norm": "batch", "critic": "projection", "cond_every_layer": True,
                       "lr": 1e-4, "lr_critic": 4e-4},
}
CONFIGS.update({name: dataclasses.replace(CONFIGS["quick-paper"], name=name, **changes)
                for name, changes in ABLATION.items()})
#: The ablation's best variant (lowest mean error at the quick budget; docs/generators.md, "Ablation: the paper's losses alone").
ABLATION_BEST = "abl-combo"
# Table II (the paper's optimiser, batch, epochs, losses) with the best variant's architecture:
# what `make reproduce PAPER_CONFIG=paper-best` trains at paper scale.
CONFIGS["paper-best"] = dataclasses.replace(CONFIGS["paper"], name="paper-best", **{
    k: v for k, v in ABLATION[ABLATION_BEST].items() if k not in ("lr", "beta1", "beta2", "n_critic", "epochs")})
DEFAULT_CONFIG = "quick"


# ====================================================================== 2. networks
def _torch():
    import torch

    return torch


def _mlp(n_in, n_out, hidden, depth):
    nn = _torch().nn
    layers, width = [], n_in
    for _ in range(depth):
        layers += [nn.Linear(width, hidden), nn.LeakyReLU(0.2)]
        width = hidden
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


def _cond_mlp(n_in, n_cond, n_out, hidden, depth, norm="none", every=False):
    """An MLP f(x, c) for the ablation: the condition c (N, n_cond) joins the input of the first
    hidden layer, or of every hidden layer (``every``); ``norm`` is none | batch | layer | spectral;
    ``n_out`` None ends at the last hidden layer (the projection critic's phi)."""
    torch = _torch()
    nn = torch.nn

    def linear(a, b):
        lin = nn.Linear(a, b)
        return nn.utils.parametrizations.spectral_norm(lin) if norm == "spectral" else lin

    class CondMLP(nn.Module):
        def __init__(self):
            super().__init__()
            self.every = every
            self.hidden = nn.ModuleList()
            width = n_in + n_cond
            for _ in range(depth):
                block = [linear(width, hidden)]
                if norm == "batch":
                    block.append(nn.BatchNorm1d(hidden))
                elif norm == "layer":
                    block.append(nn.LayerNorm(hidden))
                block.append(nn.LeakyReLU(0.2))
                self.hidden.append(nn.Sequential(*block))
                width = hidden + (n_cond if every else 0)
            self.out = linear(width, n_out) if n_out is not None else None

        def forward(self, x, c):
            h = torch.cat([x, c], 1)
            for i, block in enumerate(self.hidden):
                if i and self.every:
                    h = torch.cat([h, c], 1)
                h = block(h)
            if self.out is None:
                return h
            return self.out(torch.cat([h, c], 1) if self.every else h)

    return CondMLP()


def condition_dim(arch: dict) -> int:
    """Width of the condition features e(p_g) of an architecture."""
    return 1 + 2 * int(arch.get("fourier_features", 0)) if arch.get("cond_encoding") == "fourier" else 1


def _plain(arch: dict, which: str) -> bool:
    """Whether G (or the critic) is the paper-era network (one Sequential MLP, the keys of every
    checkpoint shipped before the ablation)."""
    if arch.get("cond_every_layer", False) or condition_dim(arch) != 1:
        return False
    if which == "G":
        return arch.get("g_norm", "none") == "none"
    return arch.get("critic_norm", "none") == "none" and arch.get("critic", "concat") == "concat"


def build_networks(arch: dict, lo, hi, target_range):
    """Generator and Critic modules for an architecture dict (see TrainConfig.architecture), made
    in that order (the order their weights are drawn in).

    lo, hi: the per-dimension map of the normalised motion u = -1 / +1 to radians (the data's box
    for the tanh output; mean -/+ std for the linear one)."""
    return generator_module(arch, lo, hi, target_range), critic_module(arch)


def generator_module(arch: dict, lo, hi, target_range):
    """The generator G of an architecture dict (see :func:`build_networks`)."""
    torch = _torch()
    nn = torch.nn
    encoding = arch.get("cond_encoding", "range")
    n_cond = condition_dim(arch)
    every = bool(arch.get("cond_every_layer", False))
    n_fourier = int(arch.get("fourier_features", 0))

    class Generator(nn.Module):
        """G(z, p_g) -> x (N, 33) in radians; ``normalised`` gives u (in [-1, 1] for tanh) instead.

        z: (N, d) in [-1, 1]; target: (N,) or (N, 1) flying distance [m].
        """

        def __init__(self):
            super().__init__()
            self.latent_dim = arch["latent_dim"]
            self.linear_output = arch.get("output", "tanh") == "linear"
            if _plain(arch, "G"):
                self.net = _mlp(arch["latent_dim"] + 1, arch["motion_dim"], arch["hidden"], arch["depth"])
            else:
                self.net = _cond_mlp(arch["latent_dim"], n_cond, arch["motion_dim"], arch["hidden"],
                                     arch["depth"], arch.get("g_norm", "none"), every)
            self.register_buffer("lo", torch.as_tensor(np.asarray(lo), dtype=torch.float32))
            self.register_buffer("hi", torch.as_tensor(np.asarray(hi), dtype=torch.float32))
            self.register_buffer("target_range", torch.as_tensor(np.asarray(target_range), dtype=torch.float32))

        def condition(self, target):
            """e(p_g) (N, n_cond): the condition features of G and of the critic."""
            target = target.reshape(-1, 1).to(self.lo.dtype)
            if encoding == "raw":
                return target
            if encoding == "standardised":
                return (target - arch["cond_mean"]) / arch["cond_std"]
            t_lo, t_hi = self.target_range[0], self.target_range[1]
            c = 2 * (target - t_lo) / (t_hi - t_lo) - 1
            if encoding == "fourier":
                freq = math.pi * 2.0 ** torch.arange(n_fourier, dtype=c.dtype, device=c.device)
                return torch.cat([c, torch.sin(c * freq), torch.cos(c * freq)], 1)
            return c

        def normalised(self, z, target):
            c = self.condition(target)
            h = self.net(torch.cat([z, c], dim=1)) if isinstance(self.net, nn.Sequential) else self.net(z, c)
            return h if self.linear_output else torch.tanh(h)

        def denormalise(self, u):
            return self.lo + (u + 1) * 0.5 * (self.hi - self.lo)

        def forward(self, z, target):
            return self.denormalise(self.normalised(z, target))

    return Generator()


def critic_module(arch: dict):
    """The critic D of an architecture dict (see :func:`build_networks`)."""
    torch = _torch()
    nn = torch.nn
    n_cond = condition_dim(arch)
    every = bool(arch.get("cond_every_layer", False))

    class Critic(nn.Module):
        """D(u, e(p_g)) -> (N / pack,), u the normalised motion (N, 33); no batch normalisation.
        With pack > 1 each group of ``pack`` consecutive throws is judged as one input."""

        def __init__(self):
            super().__init__()
            self.pack = int(arch.get("pack", 1))
            self.projection = arch.get("critic", "concat") == "projection"
            norm = arch.get("critic_norm", "none")
            if _plain(arch, "D"):
                self.net = _mlp(self.pack * (arch["motion_dim"] + 1), 1, arch["hidden"], arch["depth"])
            elif self.projection:  # phi(u) without the condition; the condition enters by projection
                self.net = _cond_mlp(arch["motion_dim"], 0, None, arch["hidden"], arch["depth"], norm, False)
                self.head = nn.Linear(arch["hidden"], 1)
                self.embed = nn.Linear(n_cond, arch["hidden"], bias=False)
            else:
                self.net = _cond_mlp(self.pack * arch["motion_dim"], self.pack * n_cond, 1, arch["hidden"],
                                     arch["depth"], norm, every)

        def forward(self, u, c):
            if self.projection:
                phi = self.net(u, u[:, :0])
                return (self.head(phi) + (self.embed(c) * phi).sum(1, keepdim=True)).squeeze(1)
            if isinstance(self.net, nn.Sequential):
                x = torch.cat([u, c], dim=1)
                return self.net(x.reshape(-1, self.pack * x.shape[1])).squeeze(1)
            k = self.pack
            return self.net(u.reshape(-1, k * u.shape[1]), c.reshape(-1, k * c.shape[1])).squeeze(1)

    return Critic()


# ====================================================================== 4. losses
def gradient_penalty(critic, real_u, fake_u, c, eps):
    """lambda-free term E[(||grad_x^ D(x^, c)||_2 - 1)^2], x^ = eps x + (1 - eps) G(z, c).

    eps: (N, 1), one per sample. The gradient is taken w.r.t. the motion x^ only, not c.
    """
    torch = _torch()
    x_hat = (eps * real_u + (1 - eps) * fake_u).requires_grad_(True)
    d = critic(x_hat, c)
    (grad,) = torch.autograd.grad(d.sum(), x_hat, create_graph=True)
    pack = getattr(critic, "pack", 1)
    if pack > 1:  # the norm of the gradient with respect to the packed input
        grad = grad.reshape(-1, pack * grad.shape[1])
    return ((grad.norm(2, dim=1) - 1) ** 2).mean()


def critic_loss(critic, real_u, fake_u, c, eps, gp_lambda):
    """L_D = E[D(G(z, c), c)] - E[D(x, c)] + lambda GP; returns (loss, wasserstein, gp)."""
    d_fake, d_real = critic(fake_u, c).mean(), critic(real_u, c).mean()
    gp = gradient_penalty(critic, real_u, fake_u, c, eps)
    return d_fake - d_real + gp_lambda * gp, d_real - d_fake, gp


def generator_adversarial_loss(critic, fake_u, c):
    """L_G = -E[D(G(z, c), c)]."""
    return -critic(fake_u, c).mean()


def critic_probe(G, D, u, c, target, z, order, noise=None) -> dict:
    """What a critic D tells apart, as gaps of its mean score E[D(u, c)] - E[D(other)] on real
    throws u with their condition features c: ``critic_gap_generated`` (G's throws for the same
    targets from latents z), ``critic_gap_condition`` (the same real throws with the conditions
    reordered by `order`: a critic that ties a motion to its landing scores these lower), and, with
    `noise`, ``critic_gap_noise3`` (u + noise). The training log and ``throwing ablation`` use it."""
    torch = _torch()
    with torch.no_grad():
        real = D(u, c).mean()
        was = G.training
        G.eval()
        fake = D(G.normalised(z, target), c).mean()
        G.train(was)
        out = {"critic_gap_generated": float(real - fake), "critic_gap_condition": float(real - D(u, c[order]).mean())}
        if noise is not None:
            out["critic_gap_noise3"] = float(real - D(u + noise, c).mean())
    return out


# ====================================================================== 5. training
#: The losses of a step, by their columns in losses.csv.
LOSSES = ("loss_d", "loss_g", "wasserstein", "gp", "consistency", "validity")
CSV_FIELDS = ("step", "epoch", *LOSSES, "seconds")


def train(data_path, run_dir, config: TrainConfig, resume=False, device="cpu", spec: TaskSpec = DEFAULT_SPEC,
          progress=True, max_steps=None, evaluate_after=True, logdir=None):
    """Train a cWGAN-GP on a dataset file; writes RUN_DIR (see module docstring). Returns a summary.

    max_steps: stop (with a checkpoint) after this many generator steps in this call
    (for tests and time-sliced runs; the run is resumable). logdir: the TensorBoard folder
    (default RUN_DIR/tb; see :class:`training.runs.TrainLog`).
    """
    x, landing, dmeta = load_training_data(data_path, spec, config.batch_size)
    config.check()
    if config.pack < 1 or config.batch_size % config.pack:
        raise UserError(f"config {config.name}: batch size {config.batch_size} is not a multiple of pack {config.pack}")
    dev = pick_device(device)
    run = runs.Run(run_dir, runs.run_key(config, spec, x, landing), CSV_FIELDS, config).open(resume)
    gan = GANTraining(config, spec, x, landing, dev)
    run.begin(gan.noise, {"G": gan.G, "D": gan.D, "opt_g": gan.opt_g, "opt_d": gan.opt_d},
              run.record(gan.arch, data_path, dev), dmeta)
    gan.prepare(x, landing)
    loop = runs.Loop(
        step=gan.step, write_generator=gan.write_generator, plot=lambda path, rows: plot_losses(path, rows, config),
        epoch=lambda k: k * config.n_critic / gan.batches.per_epoch,
        postfix=lambda v, _: dict(D=f"{v['loss_d']:.3f}", G=f"{v['loss_g']:.3f}", W=f"{v['wasserstein']:.3f}",
                                  cons=f"{v['consistency'] * 100:.1f}cm"),
        heldout=(gan.heldout, gan.heldout_metrics),
        shown=lambda v: f"loss_d={v['loss_d']:.3g}, loss_g={v['loss_g']:.3g}")
    runs.train_loop(run, loop, gan.total, max_steps, progress, logdir)
    return runs.summary(run.dir, FAMILY, config, run.step, gan.total, run.elapsed, evaluate_after, spec, device)


class GANTraining:
    """The state of one cWGAN-GP run: the normalisation, G and D with their optimisers, the noise
    generator, and (after :meth:`prepare`) the data as tensors; :meth:`step` is one generator step.

    Made in the order the run's random draws need: the networks right after
    ``torch.manual_seed(config.seed)``, then the noise generator (seeded ``seed + 1``).
    """

    def __init__(self, config: TrainConfig, spec: TaskSpec, x, landing, dev):
        from throwing.torchsim import TorchSim

        torch = _torch()
        self.config, self.spec, self.dev = config, spec, dev
        self.lo, self.hi = runs.data_ranges(x)
        # The map of u = -1 / +1 to radians: the data's box (tanh output) or mean -/+ std (linear output).
        self.norm_lo, self.norm_hi = (self.lo, self.hi) if config.output == "tanh" else (
            x.mean(0) - x.std(0).clip(1e-6), x.mean(0) + x.std(0).clip(1e-6))
        self.arch = config.architecture(spec)
        if config.cond_encoding == "standardised":
            self.arch.update(cond_mean=float(landing.mean()), cond_std=float(max(landing.std(), 1e-6)))
        torch.manual_seed(config.seed)
        G, D = build_networks(self.arch, self.norm_lo, self.norm_hi, spec.target_range)
        self.G, self.D = G.to(dev), D.to(dev)
        self.opt_g = torch.optim.Adam(self.G.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
        lr_d = config.lr if config.lr_critic is None else config.lr_critic
        self.opt_d = torch.optim.Adam(self.D.parameters(), lr=lr_d, betas=(config.beta1, config.beta2))
        self.noise = torch.Generator(device=dev).manual_seed(config.seed + 1)
        self.sim = TorchSim(spec, device=dev)

    def prepare(self, x, landing):
        """The data on the device: normalised motions u, landings, their condition features (by the
        restored G on a resume), the held-out latents, the critic's probe, the batches, the steps."""
        torch, config, dev, n = _torch(), self.config, self.dev, len(x)
        self.u_all = torch.as_tensor(2 * (x - self.norm_lo) / (self.norm_hi - self.norm_lo) - 1, dtype=torch.float32,
                                     device=dev)
        self.land_all = torch.as_tensor(landing, dtype=torch.float32, device=dev)
        with torch.no_grad():
            self.c_all = self.G.condition(self.land_all)  # the condition features e(p_g) of every throw (N, n_cond)
        self.heldout = runs.HeldOut(self.spec)
        self.z_heldout = torch.as_tensor(np.random.default_rng([config.seed, 2]).uniform(
            -1, 1, (len(self.heldout.targets), config.latent_dim)), dtype=torch.float32, device=dev)
        self.probe = torch.as_tensor(np.random.default_rng([config.seed, 3]).choice(n, min(n, 1024), replace=False),
                                     device=dev)
        self.batches = EpochBatches(n, config.batch_size, config.seed, dev)
        self.total = config.total_steps(n)

    def critic_update(self, idx):
        """One critic update on the real batch `idx` against fakes for its conditions; (L_D, W, GP)."""
        torch, config, bs = _torch(), self.config, self.config.batch_size
        z = torch.rand(bs, config.latent_dim, generator=self.noise, device=self.dev) * 2 - 1
        if config.pack > 1:  # one interpolation weight per packed group
            eps = torch.rand(bs // config.pack, 1, generator=self.noise, device=self.dev).repeat_interleave(
                config.pack, 0)
        else:
            eps = torch.rand(bs, 1, generator=self.noise, device=self.dev)
        with torch.no_grad():
            fake_u = self.G.normalised(z, self.land_all[idx])
        loss_d, wdist, gp = critic_loss(self.D, self.u_all[idx], fake_u, self.c_all[idx], eps, config.gp_lambda)
        self.opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        self.opt_d.step()
        return loss_d, wdist, gp

    def generator_loss(self, k, idx):
        """G's loss at step `k` for the conditions of the real batch `idx`: (total, adversarial L_G,
        consistency, validity), the consistency weight ramped in (``consistency_start``, ``_warmup``)."""
        torch, config = _torch(), self.config
        z = torch.rand(config.batch_size, config.latent_dim, generator=self.noise, device=self.dev) * 2 - 1
        target = self.land_all[idx]
        fake_u = self.G.normalised(z, target)
        loss_g = generator_adversarial_loss(self.D, fake_u, self.c_all[idx])
        cons = val = torch.zeros((), device=self.dev)
        if config.consistency_weight > 0 or config.validity_weight > 0:
            xm = self.G.denormalise(fake_u)
            out = self.sim(xm[:, :3], xm[:, 3:].reshape(-1, 3, self.spec.n_primitives))
            cons, val = landing_terms(self.sim, out, target, config.consistency_slack, config.validity_slack,
                                      fake_u if config.consistency_normalise else None, min_norm=0.1)
        w = ramp(k, config.consistency_start, config.consistency_warmup, self.total)
        return loss_g + w * config.consistency_weight * cons + config.validity_weight * val, loss_g, cons, val

    def step(self, k):
        """Generator step `k`: ``n_critic`` critic updates, each on the next real batch, then G's
        gradient on the last batch's conditions; ({loss column: value}, G's optimiser step)."""
        for j in range(self.config.n_critic):
            idx = self.batches(k * self.config.n_critic + j)
            loss_d, wdist, gp = self.critic_update(idx)
        total_g, loss_g, cons, val = self.generator_loss(k, idx)
        self.opt_g.zero_grad(set_to_none=True)
        total_g.backward()
        values = (loss_d, loss_g, wdist, gp, cons, val)
        return {name: float(v.detach()) for name, v in zip(LOSSES, values)}, self.opt_g.step

    def heldout_motions(self, targets):
        """G's motions (theta_init, weights) for `targets` from the fixed held-out latents."""
        torch, nj = _torch(), self.spec.n_joints
        self.G.eval()
        with torch.no_grad():
            xm = self.G(self.z_heldout, torch.as_tensor(targets, dtype=torch.float32, device=self.dev)).cpu().numpy()
        self.G.train()
        return xm[:, :nj], xm[:, nj:].reshape(len(xm), nj, -1)

    def heldout_metrics(self) -> dict:
        """The held-out landing error and the critic's gaps (:func:`critic_probe`), for TensorBoard."""
        torch, probe, dev = _torch(), self.probe, self.dev
        measured = self.heldout.measure(self.heldout_motions)
        z = torch.rand(len(probe), self.config.latent_dim, generator=torch.Generator(device=dev).manual_seed(7),
                       device=dev) * 2 - 1
        return {**measured, **critic_probe(self.G, self.D, self.u_all[probe], self.c_all[probe], self.land_all[probe],
                                           z, torch.flip(torch.arange(len(probe), device=dev), [0]))}

    def write_generator(self, path, k):
        """generator.pt after `k` steps."""
        _save_generator(path, self.G, self.arch, self.lo, self.hi, self.spec.target_range, self.spec, self.config, k,
                        self.total, norm=(self.norm_lo, self.norm_hi) if self.config.output != "tanh" else None)


def _save_generator(path, G, arch, lo, hi, target_range, spec, config, step, total, norm=None):
    """lo, hi: the data's box (what every user of a generator reads); norm: (lo, hi) of G's own
    normalisation where it differs from the box (the linear output)."""
    extra = {} if norm is None else {"norm_lo": np.asarray(norm[0]).tolist(), "norm_hi": np.asarray(norm[1]).tolist()}
    obj = runs.generator_checkpoint(FAMILY, CHECKPOINT_FORMAT, spec, arch, G, config, step, total,
                                    lo=np.asarray(lo).tolist(), hi=np.asarray(hi).tolist(),
                                    target_range=list(target_range), **extra)
    runs.atomic_torch_save(path, obj)


def draw_losses(col, s, smooth, axes, config):
    """The paper's Fig. "Training losses": L_D and L_G per generator step (smoothed)."""
    axes[0].plot(s, smooth(col["loss_d"]), label="discriminator $L_D$")
    axes[0].plot(s, smooth(col["loss_g"]), label="generator $L_G$ (adversarial part)")
    axes[0].set(xlabel="generator step", ylabel="loss", title=f"Training losses ({config.name})")
    axes[0].legend()
    axes[1].plot(s, smooth(col["wasserstein"]), label="critic's Wasserstein estimate")
    if col["consistency"].any():
        axes[1].plot(s, smooth(col["consistency"]), label="consistency |x_land - p_g| [m]")
    positive = (smooth(col["wasserstein"]) > 0).all()  # the estimate can go negative early (log scale only when not)
    axes[1].set(xlabel="generator step", yscale="log" if positive else "linear",
                title="Wasserstein estimate / consistency")
    axes[1].legend()


plot_losses = runs.loss_plot(CSV_FIELDS, draw_losses)


# ====================================================================== 6. the generator interface
class CGANGenerator(Generator):
    """A trained cWGAN-GP behind :class:`training.generators.Generator`: z ~ U[-1, 1]^d is the
    paper's latent; ``torch_module`` is the torch Generator (forward(z (N, d), target (N,))
    -> x (N, 33) in radians, differentiable)."""

    family = FAMILY

    def __init__(self, module, meta, path, device, spec: TaskSpec = DEFAULT_SPEC, **options):
        super().__init__(meta, path, device, spec, **options)
        self.torch_module = module.eval()

    def motion_vectors(self, z, target):
        torch = _torch()
        with torch.no_grad():
            zt = torch.as_tensor(z, dtype=torch.float32, device=self.device)
            tt = torch.as_tensor(target, dtype=torch.float32, device=self.device)
            return self.torch_module(zt, tt).cpu().numpy().astype(np.float64)

    def torch_motions(self, z, target):
        return self.torch_module(z.to(torch_dtype(self)), target.to(torch_dtype(self)))


def torch_dtype(gen):
    """The floating dtype of a generator's torch weights (float32 for every shipped one)."""
    return next(gen.torch_module.parameters()).dtype


def from_checkpoint(obj: dict, path, device, spec: TaskSpec = DEFAULT_SPEC, **options) -> CGANGenerator:
    """A :class:`CGANGenerator` from a checked checkpoint dict (the family's loader in
    :data:`training.generators.FAMILIES`); `options`: :attr:`Generator.OPTIONS`."""
    if obj.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path} has format {obj.get('format')}, this code reads {CHECKPOINT_FORMAT}")
    arch = obj.get("architecture", {})
    if not isinstance(arch, dict) or arch.get("motion_dim") != spec.motion_dim:
        raise UserError(f"checkpoint {path}: motion_dim {arch.get('motion_dim')} != the spec's {spec.motion_dim}")
    try:
        G, _ = build_networks(arch, obj.get("norm_lo", obj["lo"]), obj.get("norm_hi", obj["hi"]),
                              obj["target_range"])
        G.load_state_dict(obj["state_dict"])
    except Exception as e:  # noqa: BLE001
        raise UserError(f"checkpoint {path}: weights do not match its architecture {arch} "
                        f"({e.__class__.__name__})") from None
    meta = {k: v for k, v in obj.items() if k != "state_dict"}
    meta["latent_dim"] = int(arch["latent_dim"])
    return CGANGenerator(G.to(device), meta, path, device, spec, **options)
