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

import csv
import dataclasses
import json
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwing import fileio, primitives
from throwing.errors import Interrupted, UserError, seed_arg
from throwing.spec import DEFAULT_SPEC, TaskSpec

#: The shipped generator (trained by ``make train``); ``--checkpoint`` defaults to it.
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default"
#: Largest change of a motion (Euclidean, over its 33 numbers [rad]) in one refinement step.
REFINE_MAX_STEP = 0.1
#: Shipped generators by name (any --checkpoint also takes these names).
SHIPPED = {"default": DEFAULT_CHECKPOINT, "diverse": DEFAULT_CHECKPOINT.parent / "diverse"}
GENERATOR_FILE = "generator.pt"  # weights + normalisation + architecture (shipped)
STATE_FILE = "state.pt"  # full training state for --resume (not shipped)
CHECKPOINT_FORMAT = 1


# ====================================================================== 1. configs
@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of one training run (all of them; stored in RUN_DIR/config.json)."""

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
    dataset_size_hint: int | None = None
    """The dataset size this config was designed for (informational; paper: 282,500)."""
    seed: int = 0
    """Seed of initialisation, shuffling, z and epsilon."""
    checkpoint_every: float = 30.0
    """Seconds between checkpoints (and always at the end)."""
    explode_threshold: float = 1e6
    """A loss whose magnitude exceeds this (or is NaN/inf) stops the run."""

    def total_steps(self, n_data: int) -> int:
        return max(1, int(self.epochs * n_data / self.batch_size / self.n_critic))

    def architecture(self, spec: TaskSpec = DEFAULT_SPEC) -> dict:
        return {"latent_dim": self.latent_dim, "hidden": self.hidden, "depth": self.depth,
                "motion_dim": spec.motion_dim, "activation": "leaky_relu(0.2)", "output": "tanh"}


CONFIGS = {
    # Table II of the paper, losses exactly the paper's.
    "paper": TrainConfig(name="paper", epochs=1000, batch_size=1024, lr=1e-5, beta1=0.0, beta2=0.5,
                         gp_lambda=10.0, dataset_size_hint=282_500),
    # The default: trained in <= 15 min on a 2-core CPU; adds the consistency and validity terms.
    "quick": TrainConfig(name="quick", epochs=60, batch_size=256, lr=2e-4, beta1=0.0, beta2=0.9,
                         gp_lambda=10.0, consistency_weight=20.0, validity_weight=20.0, validity_slack=0.03),
    # Quick with weak consistency / validity terms: keeps the rarer modes of the data (such as the
    # throws that satisfy the paper's l2) at the cost of accuracy (docs/reproduction.md, cWGAN-GP).
    "diverse": TrainConfig(name="diverse", epochs=60, batch_size=256, lr=2e-4, beta1=0.0, beta2=0.9,
                           gp_lambda=10.0, consistency_weight=5.0, validity_weight=2.0, validity_slack=0.03,
                           consistency_slack=0.02, consistency_warmup=0.5),
    # Same budget and optimiser as quick, the paper's losses only (the side-by-side comparison).
    "quick-paper": TrainConfig(name="quick-paper", epochs=60, batch_size=256, lr=2e-4, beta1=0.0,
                               beta2=0.9, gp_lambda=10.0),
}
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


def build_networks(arch: dict, lo, hi, target_range):
    """Generator and Critic modules for an architecture dict (see TrainConfig.architecture)."""
    torch = _torch()
    nn = torch.nn

    class Generator(nn.Module):
        """G(z, p_g) -> x (N, 33) in radians; ``normalised`` gives u in [-1, 1] instead.

        z: (N, d) in [-1, 1]; target: (N,) or (N, 1) flying distance [m].
        """

        def __init__(self):
            super().__init__()
            self.latent_dim = arch["latent_dim"]
            self.net = _mlp(arch["latent_dim"] + 1, arch["motion_dim"], arch["hidden"], arch["depth"])
            self.register_buffer("lo", torch.as_tensor(np.asarray(lo), dtype=torch.float32))
            self.register_buffer("hi", torch.as_tensor(np.asarray(hi), dtype=torch.float32))
            self.register_buffer("target_range", torch.as_tensor(np.asarray(target_range), dtype=torch.float32))

        def condition(self, target):
            t_lo, t_hi = self.target_range[0], self.target_range[1]
            return (2 * (target.reshape(-1, 1) - t_lo) / (t_hi - t_lo) - 1).to(self.lo.dtype)

        def normalised(self, z, target):
            return torch.tanh(self.net(torch.cat([z, self.condition(target)], dim=1)))

        def denormalise(self, u):
            return self.lo + (u + 1) * 0.5 * (self.hi - self.lo)

        def forward(self, z, target):
            return self.denormalise(self.normalised(z, target))

    class Critic(nn.Module):
        """D(u, p_g) -> (N,), u the normalised motion (N, 33); no batch normalisation."""

        def __init__(self):
            super().__init__()
            self.net = _mlp(arch["motion_dim"] + 1, 1, arch["hidden"], arch["depth"])

        def forward(self, u, c):
            return self.net(torch.cat([u, c], dim=1)).squeeze(1)

    return Generator(), Critic()


# ====================================================================== 3. torch simulator
class TorchSim:
    """The analytic backend's contact rule in torch, batched, differentiable at a fixed release index.

    Same equations as :mod:`throwing.analytic`: joint trajectories from the closed-form
    primitives at t_k = k dt, contact margin n_e . (a_e - g), release at the first sample
    with a negative margin, exact ballistic landing on z = 0. The release index is found
    without gradient; the landing x is differentiable through the release state.
    """

    def __init__(self, spec: TaskSpec = DEFAULT_SPEC, device="cpu", dtype=None):
        torch = _torch()
        dtype = dtype or torch.float32
        self.spec = spec
        phi, dphi, ddphi = primitives.basis(spec)
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)
        self.phi, self.dphi, self.ddphi = t(phi.T), t(dphi.T), t(ddphi.T)  # (J, K)
        self.qmin, self.qmax = t(spec.joint_min)[:, None], t(spec.joint_max)[:, None]
        self.vmin, self.vmax = t(spec.velocity_min)[:, None], t(spec.velocity_max)[:, None]

    def __call__(self, theta_init, weights):
        """theta_init (N, 3), weights (N, 3, J) -> dict of (N,) tensors.

        landing_x (at the last sample where never released), released (bool), margin0 (the
        contact margin at t = 0), min_margin, and the trajectories q, qd (N, 3, K).
        """
        torch = _torch()
        spec = self.spec
        L0, L1, L2 = spec.link_lengths
        off, g = spec.bowl_normal_offset, spec.gravity
        q = theta_init[:, :, None] + weights @ self.phi
        qd, qdd = weights @ self.dphi, weights @ self.ddphi
        w, al = torch.cumsum(qd, 1), torch.cumsum(qdd, 1)
        b0 = off + q[:, 1] + q[:, 2]
        b1 = off + q[:, 2]
        psi = q[:, 0] + b0
        m = (L0 * (al[:, 0] * torch.sin(b0) - w[:, 0] ** 2 * torch.cos(b0))
             + L1 * (al[:, 1] * torch.sin(b1) - w[:, 1] ** 2 * torch.cos(b1))
             + L2 * (al[:, 2] * math.sin(off) - w[:, 2] ** 2 * math.cos(off))
             + g * torch.sin(psi))
        with torch.no_grad():
            neg = m < 0
            released = neg.any(1)
            k = torch.where(released, neg.to(torch.uint8).argmax(1), torch.full_like(released, m.shape[1] - 1,
                                                                                     dtype=torch.long))
        idx = k[:, None, None].expand(-1, 3, 1)
        qk, wk = torch.cumsum(q.gather(2, idx)[..., 0], 1), torch.cumsum(qd.gather(2, idx)[..., 0], 1)
        L = torch.as_tensor(spec.link_lengths, dtype=q.dtype, device=q.device)
        c, s = torch.cos(qk), torch.sin(qk)
        px, pz = (L * c).sum(1), (L * s).sum(1) + spec.shoulder_height
        vx, vz = (-L * wk * s).sum(1), (L * wk * c).sum(1)
        tf = (vz + torch.sqrt(torch.clamp(vz * vz + 2 * g * pz, min=1e-9))) / g
        return {"landing_x": px + vx * tf, "released": released, "margin0": m[:, 0], "psi0": psi[:, 0],
                "min_margin": m.min(1).values, "q": q, "qd": qd}

    def validity_penalty(self, out, slack: float):
        """Hinge penalties (N,): Table I limits (worst sample), contact at t = 0, release."""
        torch = _torch()
        relu = torch.relu
        q, qd = out["q"], out["qd"]
        sq, sv = slack * (self.qmax - self.qmin), slack * (self.vmax - self.vmin)
        # Worst violation over time per joint [rad; rad/s divided by 3], summed over the joints.
        lim = (relu(q - (self.qmax - sq)) + relu((self.qmin + sq) - q)
               + relu(qd - (self.vmax - sv)) / 3 + relu((self.vmin + sv) - qd) / 3).amax(2).sum(1)
        g = self.spec.gravity
        # Contact at t = 0 (at rest the margin is g sin psi0): keep psi0 inside [0, pi] by a hinge on
        # the angle itself (a hinge on g sin psi0 has no gradient at psi0 = -pi/2).
        contact = relu(slack * math.pi - out["psi0"]) + relu(out["psi0"] - (1 - slack) * math.pi)
        release = torch.where(out["released"], torch.zeros_like(contact), relu(out["min_margin"] + slack * g) / g)
        return lim + contact + release


# ====================================================================== 4. losses
def gradient_penalty(critic, real_u, fake_u, c, eps):
    """lambda-free term E[(||grad_x^ D(x^, c)||_2 - 1)^2], x^ = eps x + (1 - eps) G(z, c).

    eps: (N, 1), one per sample. The gradient is taken w.r.t. the motion x^ only, not c.
    """
    torch = _torch()
    x_hat = (eps * real_u + (1 - eps) * fake_u).requires_grad_(True)
    d = critic(x_hat, c)
    (grad,) = torch.autograd.grad(d.sum(), x_hat, create_graph=True)
    return ((grad.norm(2, dim=1) - 1) ** 2).mean()


def critic_loss(critic, real_u, fake_u, c, eps, gp_lambda):
    """L_D = E[D(G(z, c), c)] - E[D(x, c)] + lambda GP; returns (loss, wasserstein, gp)."""
    d_fake, d_real = critic(fake_u, c).mean(), critic(real_u, c).mean()
    gp = gradient_penalty(critic, real_u, fake_u, c, eps)
    return d_fake - d_real + gp_lambda * gp, d_real - d_fake, gp


def generator_adversarial_loss(critic, fake_u, c):
    """L_G = -E[D(G(z, c), c)]."""
    return -critic(fake_u, c).mean()


# ====================================================================== 5. training
CSV_FIELDS = ("step", "epoch", "loss_d", "loss_g", "wasserstein", "gp", "consistency", "validity", "seconds")


def _pick_device(name):
    torch = _torch()
    if name == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA GPU is available here (use --device cpu)")
    if name not in ("cpu", "cuda"):
        raise UserError(f"unknown device '{name}' (choose cpu or cuda)")
    return torch.device(name)


def _set_threads():
    torch = _torch()
    # One thread by default: these small MLPs gain little from a second thread, and on a shared
    # 2-core machine oversubscribed torch threads slow a run down by 10x (measured).
    n = int(os.environ.get("THROWING_THREADS", "0")) or 1
    torch.set_num_threads(n)
    return n


def data_ranges(x):
    """Per-dimension (lo, hi) of the training motions (N, 33), widened where degenerate."""
    lo, hi = x.min(0), x.max(0)
    small = (hi - lo) < 1e-6
    lo, hi = np.where(small, lo - 1e-3, lo), np.where(small, hi + 1e-3, hi)
    return lo, hi


class _Stop:
    """SIGINT/SIGTERM set a flag; the loop checkpoints at the next step boundary and stops."""

    def __init__(self):
        self.requested = False

    def __enter__(self):
        self.old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handle(self, signum, frame):
        if self.requested:  # second Ctrl-C: stop at once
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)


def train(data_path, run_dir, config: TrainConfig, resume=False, device="cpu", spec: TaskSpec = DEFAULT_SPEC,
          progress=True, max_steps=None, evaluate_after=True):
    """Train a cWGAN-GP on a dataset file; writes RUN_DIR (see module docstring). Returns a summary.

    max_steps: stop (with a checkpoint) after this many generator steps in this call
    (for tests and time-sliced runs; the run is resumable).
    """
    from training.dataset import load_dataset

    torch = _torch()
    run_dir = Path(run_dir)
    th, w, landing, dmeta = load_dataset(data_path, spec)
    x = fileio.flatten(th, w)
    n = len(x)
    if n < config.batch_size:
        raise UserError(f"dataset {data_path} has {n} motions, fewer than the batch size {config.batch_size}")
    state_path, cfg_path = run_dir / STATE_FILE, run_dir / "config.json"
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"--out {run_dir} exists and is not a directory")
    if not run_dir.parent.is_dir():
        raise UserError(f"output directory {run_dir.parent} does not exist")
    key = {"config": dataclasses.asdict(config), "spec_fingerprint": spec.fingerprint(),
           "dataset": {"size": n, "fingerprint": _data_fingerprint(x, landing)}}
    if resume:
        if not state_path.exists():
            raise UserError(f"--resume: {run_dir} holds no checkpoint ({STATE_FILE}); start without --resume")
    elif state_path.exists():
        raise UserError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    dev = _pick_device(device)
    threads = _set_threads()
    run_dir.mkdir(exist_ok=True)

    lo, hi = data_ranges(x)
    t_range = spec.target_range
    arch = config.architecture(spec)
    torch.manual_seed(config.seed)
    G, D = build_networks(arch, lo, hi, t_range)
    G, D = G.to(dev), D.to(dev)
    opt_g = torch.optim.Adam(G.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    opt_d = torch.optim.Adam(D.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    noise = torch.Generator(device=dev).manual_seed(config.seed + 1)
    sim = TorchSim(spec, device=dev)
    rows, step, elapsed = [], 0, 0.0
    if resume:
        st = _load_state(state_path)
        if st["key"] != key:
            raise UserError(f"--resume: {run_dir} was trained with another config, spec or dataset; "
                            "rerun with those or choose another --out")
        G.load_state_dict(st["G"]), D.load_state_dict(st["D"])
        opt_g.load_state_dict(st["opt_g"]), opt_d.load_state_dict(st["opt_d"])
        noise.set_state(st["noise"])
        step, elapsed, rows = st["step"], st["elapsed"], [tuple(r) for r in st["rows"]]
    else:
        fileio.save_json(cfg_path, {"config": dataclasses.asdict(config), "architecture": arch,
                                    "data": str(data_path), "dataset": key["dataset"],
                                    "spec_fingerprint": spec.fingerprint(), "device": str(dev),
                                    "threads": threads})
        fileio.save_json(run_dir / "dataset_meta.json", dmeta)

    u_all = torch.as_tensor(2 * (x - lo) / (hi - lo) - 1, dtype=torch.float32, device=dev)
    c_all = torch.as_tensor(2 * (landing - t_range[0]) / (t_range[1] - t_range[0]) - 1,
                            dtype=torch.float32, device=dev)[:, None]
    land_all = torch.as_tensor(landing, dtype=torch.float32, device=dev)
    nb = n // config.batch_size  # full batches per epoch (the remainder is dropped)
    total = config.total_steps(n)
    stop_at = total if max_steps is None else min(total, step + max_steps)
    perm_cache = {}

    def batch(i):  # critic iteration i -> index tensor of its real batch
        e, b = divmod(i, nb)
        if e not in perm_cache:
            perm_cache.clear()
            perm_cache[e] = torch.as_tensor(np.random.default_rng([config.seed, e]).permutation(n), device=dev)
        return perm_cache[e][b * config.batch_size:(b + 1) * config.batch_size]

    def split(xu):
        xm = G.denormalise(xu)
        return xm[:, :3], xm[:, 3:].reshape(-1, 3, spec.n_primitives)

    def save(final=False):
        nonlocal last_save
        st = {"key": key, "G": G.state_dict(), "D": D.state_dict(), "opt_g": opt_g.state_dict(),
              "opt_d": opt_d.state_dict(), "noise": noise.get_state(), "step": step, "elapsed": elapsed,
              "rows": rows}
        _atomic_torch_save(state_path, st)
        _save_generator(run_dir / GENERATOR_FILE, G, arch, lo, hi, t_range, spec, config, step, total)
        _write_csv(run_dir / "losses.csv", rows)
        last_save = time.perf_counter()

    from tqdm import tqdm

    bar = tqdm(total=total, initial=step, desc=f"train {config.name}", unit="step", disable=not progress,
               smoothing=0.05, dynamic_ncols=True)
    last_save = time.perf_counter()
    t0 = time.perf_counter() - elapsed
    bs = config.batch_size
    stopped = None
    try:
        with _Stop() as stop:
            while step < stop_at:
                # ---- critic: n_critic updates, each on one real batch, fakes with its conditions
                for j in range(config.n_critic):
                    idx = batch(step * config.n_critic + j)
                    real_u, c = u_all[idx], c_all[idx]
                    z = torch.rand(bs, config.latent_dim, generator=noise, device=dev) * 2 - 1
                    eps = torch.rand(bs, 1, generator=noise, device=dev)
                    with torch.no_grad():
                        fake_u = G.normalised(z, land_all[idx])
                    loss_d, wdist, gp = critic_loss(D, real_u, fake_u, c, eps, config.gp_lambda)
                    opt_d.zero_grad(set_to_none=True)
                    loss_d.backward()
                    opt_d.step()
                # ---- generator: conditions of the last real batch
                z = torch.rand(bs, config.latent_dim, generator=noise, device=dev) * 2 - 1
                target = land_all[idx]
                fake_u = G.normalised(z, target)
                loss_g = generator_adversarial_loss(D, fake_u, c)
                cons = val = torch.zeros((), device=dev)
                if config.consistency_weight > 0 or config.validity_weight > 0:
                    out = sim(*split(fake_u))
                    # Only throws that hold the ball at t = 0 and release it later: elsewhere the
                    # landing's gradient leads to the degenerate "drop it at t = 0" solution.
                    ok = ((out["margin0"] >= 0) & out["released"]).to(target.dtype)
                    err = torch.relu((out["landing_x"] - target).abs() - config.consistency_slack * target)
                    if config.consistency_normalise:
                        (gl,) = torch.autograd.grad(out["landing_x"].sum(), fake_u, retain_graph=True)
                        err = err / gl.norm(dim=1).detach().clamp(min=0.1)
                    cons = (err * ok).sum() / ok.sum().clamp(min=1.0)
                    val = sim.validity_penalty(out, config.validity_slack).mean()
                ramp = min(1.0, max(0.0, step - config.consistency_start * total)
                           / max(1.0, config.consistency_warmup * total))
                total_g = loss_g + ramp * config.consistency_weight * cons + config.validity_weight * val
                opt_g.zero_grad(set_to_none=True)
                total_g.backward()
                values = [float(v.detach()) for v in (loss_d, loss_g, wdist, gp, cons, val)]
                if not _losses_ok(values, config.explode_threshold):
                    stopped = (f"loss became {'NaN/inf' if not all(map(math.isfinite, values)) else 'too large'} "
                               f"at step {step + 1} (loss_d={values[0]:.3g}, loss_g={values[1]:.3g}); "
                               f"the last good checkpoint (step {_saved_step(state_path)}) is kept in {run_dir}")
                    break
                opt_g.step()
                step += 1
                elapsed = time.perf_counter() - t0
                rows.append((step, round(step * config.n_critic / nb, 4), *[round(v, 6) for v in values],
                             round(elapsed, 2)))
                bar.update(1)
                if step % 20 == 0:
                    bar.set_postfix(D=f"{values[0]:.3f}", G=f"{values[1]:.3f}", W=f"{values[2]:.3f}",
                                    cons=f"{values[4] * 100:.1f}cm")
                if stop.requested:
                    break
                if time.perf_counter() - last_save > config.checkpoint_every:
                    save()
            interrupted = stop.requested
    except KeyboardInterrupt:
        interrupted = True
        stopped = stopped or f"interrupted hard; the last checkpoint (step {_saved_step(state_path)}) is kept"
    finally:
        bar.close()
    if stopped:
        if rows:
            _write_csv(run_dir / "losses.csv", [r for r in rows if r[0] <= (_saved_step(state_path) or 0)])
        raise UserError(stopped)
    save()
    plot_losses(run_dir / "losses.png", rows, config)
    if interrupted:
        raise Interrupted(f"interrupted at step {step}/{total}; checkpoint saved, continue with "
                        f"'throwing train --resume' and the same arguments")
    summary = {"run_dir": str(run_dir), "config": config.name, "steps": step, "total_steps": total,
               "seconds": round(elapsed, 1), "done": step >= total}
    if step >= total and evaluate_after:
        summary["evaluation"] = evaluate(run_dir, n=1000, backend="analytic", seed=0, out_dir=run_dir,
                                         spec=spec, device=device)
    return summary


def _losses_ok(values, threshold):
    """False when a loss is NaN/inf or its magnitude exceeds `threshold` (the run stops)."""
    return all(math.isfinite(v) and abs(v) < threshold for v in values)


def _data_fingerprint(x, landing):
    import hashlib

    h = hashlib.sha256(np.ascontiguousarray(x, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(landing, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def _atomic_torch_save(path, obj):
    torch = _torch()
    fileio.atomic_write(path, lambda tmp: torch.save(obj, tmp))


def _load_state(path):
    torch = _torch()
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a user error here
        raise UserError(f"training state {path} is corrupt or unreadable ({e.__class__.__name__})") from None


def _saved_step(path):
    try:
        return _load_state(path)["step"]
    except UserError:
        return None
    except Exception:  # noqa: BLE001
        return None


def _save_generator(path, G, arch, lo, hi, target_range, spec, config, step, total):
    state = {k: v.detach().cpu() for k, v in G.state_dict().items()}
    obj = {"format": CHECKPOINT_FORMAT, "kind": "throwing-generator", "spec_fingerprint": spec.fingerprint(),
           "spec": spec.to_dict(), "architecture": arch, "state_dict": state, "lo": np.asarray(lo).tolist(),
           "hi": np.asarray(hi).tolist(), "target_range": list(target_range),
           "config": dataclasses.asdict(config), "step": step, "total_steps": total}
    _atomic_torch_save(path, obj)


def _write_csv(path, rows):
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(CSV_FIELDS)
            wr.writerows(rows)

    fileio.atomic_write(path, write)


def plot_losses(path, rows, config):
    """The paper's Fig. "Training losses": L_D and L_G per generator step (smoothed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return
    a = np.asarray(rows, dtype=np.float64)
    k = max(1, len(a) // 200)
    smooth = lambda v: np.convolve(v, np.ones(k) / k, mode="valid")
    s = a[k - 1:, 0] if k > 1 else a[:, 0]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    axes[0].plot(s, smooth(a[:, 2]), label="discriminator $L_D$")
    axes[0].plot(s, smooth(a[:, 3]), label="generator $L_G$ (adversarial part)")
    axes[0].set(xlabel="generator step", ylabel="loss", title=f"Training losses ({config.name})")
    axes[0].legend()
    axes[1].plot(s, smooth(a[:, 4]), label="critic's Wasserstein estimate")
    if a[:, 6].any():
        axes[1].plot(s, smooth(a[:, 6]), label="consistency |x_land - p_g| [m]")
    axes[1].set(xlabel="generator step", yscale="log", title="Wasserstein estimate / consistency")
    axes[1].legend()
    for ax in axes:
        ax.grid(alpha=0.3)
    fileio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


# ====================================================================== 6. the Python API
class GeneratorWrapper:
    """A trained generator for numpy users (the search stage).

    Attributes: latent_dim (d), target_range (lo, hi) [m] it was trained on,
    spec_fingerprint, torch_module (the torch Generator: forward(z (N, d), target (N,))
    -> x (N, 33) in radians, differentiable), checkpoint (path), meta (the checkpoint dict
    without weights).
    """

    def __init__(self, module, meta, path, device):
        self.torch_module = module.eval()
        self.meta = meta
        self.checkpoint = Path(path)
        self.device = device
        self.latent_dim = int(meta["architecture"]["latent_dim"])
        self.target_range = tuple(float(v) for v in meta["target_range"])
        self.spec_fingerprint = meta["spec_fingerprint"]
        self.spec = DEFAULT_SPEC
        self.refine_steps = 0  # set by load_generator(refine_steps=...)

    def generate(self, z, target, batch_size=65536):
        """Motions for latent z (N, d) in [-1, 1] and target (N,) or scalar [m].

        Returns theta_init (N, 3) and weights (N, 3, J), float64 numpy; deterministic.
        """
        torch = _torch()
        z = np.array(z, dtype=np.float64)  # a writable copy (torch warns on read-only arrays)
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise UserError(f"z must have shape (N, {self.latent_dim}), got {z.shape}")
        target = np.array(np.broadcast_to(np.asarray(target, dtype=np.float64), (len(z),)))
        out = []
        with torch.no_grad():
            for i in range(0, len(z), batch_size):
                zt = torch.as_tensor(z[i:i + batch_size], dtype=torch.float32, device=self.device)
                tt = torch.as_tensor(target[i:i + batch_size], dtype=torch.float32, device=self.device)
                out.append(self.torch_module(zt, tt).cpu().numpy().astype(np.float64))
        x = np.concatenate(out) if out else np.zeros((0, self.spec.motion_dim))
        if self.refine_steps:
            x = self.refine(x, target, self.refine_steps)
        th, w = fileio.unflatten(x, self.spec)
        return np.ascontiguousarray(th), np.ascontiguousarray(w)

    def refine(self, x, target, steps):
        """Beyond the paper: Gauss-Newton steps on the landing through the differentiable analytic
        simulator (:class:`TorchSim`, float64). Each step moves every motion x (N, 33) by the
        least-norm change that makes its linearised landing equal the target; the shape of
        the throw (what the latent search selects for) is kept, its landing error shrinks."""
        torch = _torch()
        sim = TorchSim(self.spec, dtype=torch.float64)
        xt = torch.as_tensor(x, dtype=torch.float64)
        c = torch.as_tensor(target, dtype=torch.float64)
        nj = self.spec.n_joints
        for _ in range(steps):
            xt.requires_grad_(True)
            landing = sim(xt[:, :nj], xt[:, nj:].reshape(len(xt), nj, -1))["landing_x"]
            grad, = torch.autograd.grad(landing.sum(), xt)
            with torch.no_grad():
                step = torch.nan_to_num(((landing - c) / (grad * grad).sum(1).clamp(min=1e-12))[:, None] * grad)
                # A flat landing gradient would ask for a huge move: cap each step's size.
                norm = step.norm(dim=1, keepdim=True)
                step = step * torch.clamp(REFINE_MAX_STEP / norm.clamp(min=1e-12), max=1.0)
                xt = (xt - step).detach()
        return xt.numpy()


def _resolve_checkpoint(checkpoint):
    if checkpoint is not None and str(checkpoint) in SHIPPED:
        checkpoint = SHIPPED[str(checkpoint)]
    path = Path(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint)
    if path.is_dir():
        path = path / GENERATOR_FILE
    if not path.exists():
        where = "the shipped default generator" if checkpoint is None else "checkpoint"
        raise UserError(f"{where} {path} does not exist (train one with 'throwing train' / 'make train')")
    return path


def load_generator(checkpoint=None, device="cpu", spec: TaskSpec = DEFAULT_SPEC,
                   refine_steps: int = 0) -> GeneratorWrapper:
    """Load a trained generator: a RUN_DIR, its generator.pt, or None for the shipped default.

    Raises UserError (one line) on a missing/corrupt checkpoint or one of another spec or architecture.
    """
    torch = _torch()
    path = _resolve_checkpoint(checkpoint)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001
        raise UserError(f"checkpoint {path} is corrupt or not a generator checkpoint ({e.__class__.__name__})") from None
    if not isinstance(obj, dict) or obj.get("kind") != "throwing-generator":
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint")
    if obj.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path} has format {obj.get('format')}, this code reads {CHECKPOINT_FORMAT}")
    if obj.get("spec_fingerprint") != spec.fingerprint():
        raise UserError(f"checkpoint {path} was trained for another task spec "
                        f"({obj.get('spec_fingerprint')} != {spec.fingerprint()})")
    arch = obj.get("architecture", {})
    if arch.get("motion_dim") != spec.motion_dim:
        raise UserError(f"checkpoint {path}: motion_dim {arch.get('motion_dim')} != the spec's {spec.motion_dim}")
    try:
        G, _ = build_networks(arch, obj["lo"], obj["hi"], obj["target_range"])
        G.load_state_dict(obj["state_dict"])
    except Exception as e:  # noqa: BLE001
        raise UserError(f"checkpoint {path}: weights do not match its architecture {arch} "
                        f"({e.__class__.__name__})") from None
    dev = _pick_device(device)
    meta = {k: v for k, v in obj.items() if k != "state_dict"}
    if refine_steps < 0:
        raise UserError(f"--refine-steps must be >= 0, got {refine_steps}")
    gen = GeneratorWrapper(G.to(dev), meta, path, dev)
    gen.refine_steps = int(refine_steps)
    return gen


# ====================================================================== 7. generate / evaluate
def sample_inputs(n, latent_dim, target=None, target_range=None, seed=0):
    """z ~ U[-1, 1]^d and targets (fixed, or U[target_range]) from one seeded stream."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1.0, 1.0, (n, latent_dim))
    t = np.full(n, float(target)) if target is not None else rng.uniform(*target_range, n)
    return z, t


def check_targets(targets, gen: GeneratorWrapper, allow_extrapolation=False):
    lo, hi = gen.target_range
    t = np.asarray(targets, dtype=np.float64)
    if not np.isfinite(t).all():
        raise UserError("targets must be finite")
    if not allow_extrapolation and ((t < lo - 1e-12).any() or (t > hi + 1e-12).any()):
        raise UserError(f"target outside the range the generator was trained on [{lo}, {hi}] m "
                        "(pass --allow-extrapolation to generate anyway)")


def generate(checkpoint, n, out, target=None, target_range=None, seed=0, allow_extrapolation=False,
             device="cpu"):
    """Write n generated motions (theta_init, weights, target, z) to `out`; returns the path."""
    if n <= 0:
        raise UserError(f"--n must be positive, got {n}")
    if target_range is not None and not target_range[0] <= target_range[1]:
        raise UserError(f"--target-range A B needs A <= B, got {target_range}")
    out = fileio.check_writable(out)
    gen = load_generator(checkpoint, device)
    if target is not None:
        check_targets([target], gen, allow_extrapolation)
    else:
        check_targets(list(target_range), gen, allow_extrapolation)
    z, t = sample_inputs(n, gen.latent_dim, target, target_range, seed)
    th, w = gen.generate(z, t)
    meta = {"kind": "throwing-motions", "source": "generate", "checkpoint": str(gen.checkpoint),
            "spec_fingerprint": gen.spec_fingerprint, "seed": seed, "latent_dim": gen.latent_dim}
    fileio.save_npz(out, meta=meta, theta_init=th, weights=w, target=t, z=z)
    return out


#: A throw "drops the ball" (the paper's failure case) when it never releases, or lands short of
#: the target by more than this fraction of the target (released far too early).
DROP_SHORT_FRACTION = 0.2


def diversity_for_target(gen, target, n=200, seed=0, dataset_std=None):
    """Spread of generated motions for one fixed target across z, in units of the data range.

    std_mean: per-dimension standard deviation averaged over the 33 dimensions, u = (x - lo) / (hi - lo)
    (uniform on the whole box: 0.289); nn_median: median nearest-neighbour distance in u.
    """
    z, t = sample_inputs(n, gen.latent_dim, target=target, seed=seed + 7)
    th, w = gen.generate(z, t)
    lo, hi = np.asarray(gen.meta["lo"]), np.asarray(gen.meta["hi"])
    u = (fileio.flatten(th, w) - lo) / (hi - lo)
    d2 = ((u[:, None] - u[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    out = {"target": float(target), "n": int(n), "std_mean": float(u.std(0).mean()),
           "std_min": float(u.std(0).min()), "nn_median": float(np.median(np.sqrt(d2.min(1)))),
           "theta_init_std_deg": np.degrees(th.std(0)).round(2).tolist()}
    return out, th, w


def situation_coverage(checkpoint=None, situation="l2", target=1.0, n=20_000, seed=0) -> float:
    """Share of n motions G(z, target), z ~ U[-1, 1]^d, whose kinematic objective for a situation
    (name or path, see search.situations) is exactly 0: what the latent search can find at all."""
    from search import objective, situations

    gen = checkpoint if isinstance(checkpoint, GeneratorWrapper) else load_generator(checkpoint)
    sit = situations.load(situation) if isinstance(situation, (str, Path)) else situation
    z, t = sample_inputs(n, gen.latent_dim, target=target, seed=seed)
    th, w = gen.generate(z, t)
    return float(np.mean(sum(objective.kinematic_terms(th, w, sit).values()) == 0))


def evaluate(checkpoint=None, n=1000, backend="analytic", seed=0, out_dir=None, spec: TaskSpec = DEFAULT_SPEC,
             device="cpu", refine_steps=0):
    """The paper's evaluation: n motions, targets U[target_range], z U[-1, 1]^d, simulated by `backend`.

    Error counts a motion that never releases as landing at x = 0 (the search's convention);
    the error over released throws only is reported beside it.
    """
    from throwing.backends import get_backend

    if n <= 0:
        raise UserError(f"--n must be positive, got {n}")
    simulate = get_backend(backend)
    if out_dir is not None:
        out_dir = Path(out_dir)
        if out_dir.exists() and not out_dir.is_dir():
            raise UserError(f"--out-dir {out_dir} is not a directory")
        if not out_dir.parent.is_dir():
            raise UserError(f"output directory {out_dir.parent} does not exist")
    gen = load_generator(checkpoint, device, spec, refine_steps=refine_steps)
    z, t = sample_inputs(n, gen.latent_dim, target_range=gen.target_range, seed=seed)
    th, w = gen.generate(z, t)
    res = simulate(th, w, spec)
    x = np.asarray(res["landing_x"], dtype=np.float64)
    released = np.asarray(res["released"], dtype=bool) & np.isfinite(x)
    valid = np.asarray(res["valid"], dtype=bool)
    xl = np.where(released, x, 0.0)
    err = np.abs(xl - t)
    drop = ~released | (t - xl > DROP_SHORT_FRACTION * t)
    div, _, _ = diversity_for_target(gen, float(np.mean(gen.target_range)), seed=seed)
    # Landing spread of the fixed-target set, and its validity.
    zd, td = sample_inputs(div["n"], gen.latent_dim, target=div["target"], seed=seed + 7)
    rd = simulate(*gen.generate(zd, td), spec)
    div["landing_std_cm"] = float(np.nanstd(rd["landing_x"]) * 100)
    div["valid_fraction"] = float(np.mean(rd["valid"]))
    pct = lambda a: float(np.mean(a) * 100) if len(a) else None
    result = {
        "backend": backend, "n": int(n), "seed": int(seed), "checkpoint": str(gen.checkpoint),
        "config": gen.meta.get("config", {}).get("name"), "step": gen.meta.get("step"),
        "mean_error_cm": float(err.mean() * 100),
        "mean_error_pct": pct(err / t),
        "median_error_pct": float(np.median(err / t) * 100),
        "mean_error_pct_released": pct((err / t)[released]),
        "mean_error_pct_valid": pct((err / t)[valid]),
        "valid_fraction": float(valid.mean()),
        "released_fraction": float(released.mean()),
        "drop_fraction": float(drop.mean()),
        "within_limits_fraction": float(np.mean(res["within_limits"])),
        "contact_at_start_fraction": float(np.mean(res["contact_at_start"])),
        "diversity": div,
        "definitions": {
            "error": "|landing_x - target|, landing_x = 0 where the ball is never released",
            "valid": "released, landing in target_range, contact at t = 0, Table I limits at every sample",
            "drop": f"never released, or landing short of the target by more than {DROP_SHORT_FRACTION:.0%} of it",
            "diversity": "spread of 200 motions for one fixed target (mid-range) across z, per-dimension std "
                         "in units of the data range (uniform box: 0.289), nearest-neighbour median distance",
        },
    }
    result["refine_steps"] = int(refine_steps)
    if out_dir is not None:
        out_dir.mkdir(exist_ok=True)
        name = "evaluation.json" if backend == "analytic" else f"evaluation_{backend}.json"
        if refine_steps:
            name = name.replace(".json", f"_refine{refine_steps}.json")
        fileio.save_json(out_dir / name, result)
        plot_accuracy(out_dir / (name.replace(".json", ".png")), t, xl, released, valid, result)
        result["out"] = str(out_dir / name)
    return result


def plot_accuracy(path, target, landing, released, valid, result):
    """The paper's Fig. "Relationship between the target positions and the flying distance"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 4.4), constrained_layout=True)
    ax.scatter(target[valid], landing[valid], s=5, alpha=0.6, label="valid")
    bad = ~valid
    ax.scatter(target[bad], landing[bad], s=7, color="tab:red", alpha=0.7, label="invalid / dropped")
    lo, hi = float(target.min()), float(target.max())
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="landing = target")
    ax.set(xlabel="target position [m]", ylabel="flying distance [m]",
           title=f"{result['backend']}: mean error {result['mean_error_pct']:.1f} % "
                 f"({result['mean_error_cm']:.1f} cm)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fileio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


# ====================================================================== command line
def cmd_train(args):
    if args.config not in CONFIGS:
        raise UserError(f"unknown config '{args.config}' (choose from {', '.join(CONFIGS)})")
    config = dataclasses.replace(CONFIGS[args.config], seed=args.seed)
    if args.epochs is not None:
        if args.epochs <= 0:
            raise UserError(f"--epochs must be positive, got {args.epochs}")
        config = dataclasses.replace(config, epochs=args.epochs)
    if args.max_steps is not None and args.max_steps <= 0:
        raise UserError(f"--max-steps must be positive, got {args.max_steps}")
    summary = train(args.data, args.out, config, resume=args.resume, device=args.device,
                    progress=not args.quiet, max_steps=args.max_steps)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        line = f"{summary['steps']}/{summary['total_steps']} steps in {summary['seconds']:.0f} s -> {args.out}"
        ev = summary.get("evaluation")
        if ev:
            line += (f"; analytic: mean error {ev['mean_error_pct']:.2f} % ({ev['mean_error_cm']:.2f} cm), "
                     f"valid {ev['valid_fraction']:.1%}, drop {ev['drop_fraction']:.1%}")
        print(line)


def cmd_generate(args):
    if (args.target is None) == (args.target_range is None):
        raise UserError("give exactly one of --target D or --target-range A B")
    out = generate(args.checkpoint, args.n, args.out, target=args.target, target_range=args.target_range,
                   seed=args.seed, allow_extrapolation=args.allow_extrapolation, device=args.device)
    print(f"{args.n} motions -> {out}")


def cmd_evaluate(args):
    r = evaluate(args.checkpoint, n=args.n, backend=args.backend, seed=args.seed, out_dir=args.out_dir,
                 device=args.device, refine_steps=args.refine_steps)
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        d = r["diversity"]
        print(f"{r['n']} motions on {r['backend']}: mean error {r['mean_error_pct']:.2f} % "
              f"({r['mean_error_cm']:.2f} cm), valid {r['valid_fraction']:.1%}, drop {r['drop_fraction']:.1%}, "
              f"diversity std {d['std_mean']:.3f} (nn {d['nn_median']:.3f}) at {d['target']:.2f} m"
              + (f" -> {r['out']}" if "out" in r else ""))


def register(sub):
    p = sub.add_parser("train", help="train the conditional WGAN-GP",
                       description="Train the cWGAN-GP on a dataset from 'throwing data'. RUN_DIR gets "
                                   "checkpoints, config.json, losses.csv, losses.png and evaluation.json. "
                                   "Ctrl-C saves a checkpoint; --resume continues it.")
    p.add_argument("--data", required=True, help="DATA.npz from 'throwing data'")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--config", default=DEFAULT_CONFIG, help=f"{' | '.join(CONFIGS)} (default {DEFAULT_CONFIG})")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR from its last checkpoint")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--epochs", type=float, default=None, help="override the config's epochs")
    p.add_argument("--max-steps", type=int, default=None, help="stop (resumably) after this many steps")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("generate", help="generate motions with a trained generator",
                       description="Generate N motions (theta_init, weights, target, z) for a target or a "
                                   "range of targets, z ~ U[-1, 1]^d.")
    p.add_argument("--checkpoint", default=None, help="RUN_DIR or generator.pt (default: the shipped generator)")
    p.add_argument("--n", type=int, required=True, help="number of motions")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target", type=float, default=None, help="one target distance D [m]")
    g.add_argument("--target-range", type=float, nargs=2, metavar=("A", "B"), default=None,
                   help="targets uniform in [A, B] [m]")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    p.add_argument("--out", required=True, help="output MOTIONS.npz")
    p.add_argument("--allow-extrapolation", action="store_true",
                   help="allow targets outside the range the generator was trained on")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("evaluate", help="evaluate a generator (the paper's accuracy figure)",
                       description="Generate motions for targets uniform over the target range and "
                                   "simulate them: mean error, valid and drop fractions, diversity, a PNG.")
    p.add_argument("--checkpoint", default=None, help="RUN_DIR or generator.pt (default: the shipped generator)")
    p.add_argument("--n", type=int, default=1000, help="number of motions (default 1000, as the paper)")
    p.add_argument("--backend", default="analytic", help="analytic (default) or mujoco")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    p.add_argument("--out-dir", default=None, help="write evaluation[_BACKEND][_refineN].json and .png here")
    p.add_argument("--refine-steps", type=int, default=0,
                   help="beyond the paper: Gauss-Newton landing refinement steps on each generated motion "
                        "(default 0 = the paper)")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.set_defaults(func=cmd_evaluate)
