"""SNK's per-pair optimisation: three networks trained from scratch on one pair (method.md sections 2-6).

Shape 1 is the target (encoded), shape 2 the source (deformed). `fit_pair` takes plain arrays per shape
and a configuration, and returns the lowest-loss outputs with the loss curve per term.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager

import numpy as np
import scipy.sparse as sp
import torch
from torch import nn

from .decoder import OffsetDecoder, PrismDecoder
from .diffusion_net import DiffusionNet, Ops
from .fmap import fmap_from_soft, soft_map, solve_fmap
from .primo import arap_energy, primo_energy

LOSS_TERMS = ("mse", "fmap", "cycle", "primo", "arap")


def sparse_to_torch(A: sp.spmatrix, device, dtype) -> torch.Tensor:
    A = A.tocoo()
    idx = torch.from_numpy(np.vstack([A.row, A.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(A.data), A.shape, check_invariants=False).coalesce().to(device=device, dtype=dtype)


def shape_tensors(arrays: dict, cfg: dict, device, dtype) -> dict:
    """Per-shape arrays (xyz, faces, mass, evals, evecs, gradX, gradY, normals, edges, input) as tensors.

    Read-only arrays (the shapes' shared eigenpairs) are copied: a tensor must not alias memory that
    numpy has marked unwritable."""
    T = lambda a: torch.as_tensor(np.require(a, requirements="W"), dtype=dtype, device=device)  # noqa: E731
    k_eig = cfg["k_eig"]
    out = {
        "xyz": T(arrays["xyz"]), "faces": torch.as_tensor(arrays["faces"], dtype=torch.long, device=device),
        "mass": T(arrays["mass"]), "evals": T(arrays["evals"][:k_eig]), "evecs": T(arrays["evecs"][:, :k_eig]),
        "normals": T(arrays["normals"]), "input": T(arrays["input"]),
    }
    out["ops"] = Ops(out["mass"], out["evals"], out["evecs"],
                     sparse_to_torch(arrays["gradX"], device, dtype), sparse_to_torch(arrays["gradY"], device, dtype))
    e = arrays["edges"]
    out["edges"] = {k: torch.as_tensor(e[k], device=device, dtype=dtype if k == "weight" else torch.long)
                    for k in ("a", "b", "f", "g", "weight")}
    ring = np.concatenate([np.stack([e["a"], e["b"]]), np.stack([e["b"], e["a"]])], axis=1)
    out["ring"] = torch.as_tensor(ring, dtype=torch.long, device=device)
    return out


class SNKNets(nn.Module):
    """Feature extractor (Siamese), encoder and decoder, or the ablations' replacements."""

    def __init__(self, cfg: dict, c_in: int, n1: int, n2: int):
        super().__init__()
        drop = bool(cfg["dropout"])
        w, nb = cfg["width"], cfg["blocks"]
        if cfg["features"] == "free":
            self.free1 = nn.Parameter(torch.randn(n1, cfg["feat_dim"]) * 0.1)
            self.free2 = nn.Parameter(torch.randn(n2, cfg["feat_dim"]) * 0.1)
        else:
            self.extractor = DiffusionNet(c_in, cfg["feat_dim"], w, nb, drop)
        if cfg["encoder"] == "latent":
            self.latent = nn.Parameter(torch.zeros(cfg["latent_dim"]))
        elif cfg["encoder"] == "diffusionnet":
            self.encoder = DiffusionNet(3, cfg["latent_dim"], w, nb, drop)
        else:
            raise ValueError(f"unknown encoder {cfg['encoder']!r} (diffusionnet or latent)")
        if cfg["decoder"] == "prism":
            self.decoder = PrismDecoder(cfg["latent_dim"], cfg["decoder_width"], nb, cfg["decoder_feat"], drop,
                                        cfg.get("decoder_mlp", 512))
        else:
            self.decoder = OffsetDecoder(cfg["decoder"], cfg["latent_dim"], cfg["decoder_width"], nb, drop)
        if float(cfg.get("pose_lr", 0.0)):
            self.pose = nn.Parameter(torch.zeros(3))  # the source's rigid turn, axis times angle


def skew(w: torch.Tensor) -> torch.Tensor:
    z = torch.zeros((), dtype=w.dtype, device=w.device)
    return torch.stack([torch.stack([z, -w[2], w[1]]), torch.stack([w[2], z, -w[0]]), torch.stack([-w[1], w[0], z])])


def posed_source(nets: SNKNets, s2: dict, cfg: dict) -> tuple[dict, torch.Tensor | None]:
    """The source under the fit's own rigid turn Q (`pose_lr` > 0; None where off): xyz, normals and an
    xyz input turned about the centroid, so the fit can move a start that is some way off the right pose."""
    if not hasattr(nets, "pose"):
        return s2, None
    Q = torch.linalg.matrix_exp(skew(nets.pose))
    out = {**s2, "xyz": s2["xyz"] @ Q, "normals": s2["normals"] @ Q}
    if cfg["features"] == "xyz":
        out["input"] = s2["input"] @ Q
    return out, Q


class Timers(dict):
    """Seconds per stage, summed over calls. With `sync`, CUDA is synchronised at each stage so GPU
    stages are timed honestly (at some cost); without, GPU stage times are only indicative."""

    def __init__(self, device, sync: bool = True):
        super().__init__()
        self.cuda = torch.device(device).type == "cuda" and sync

    @contextmanager
    def __call__(self, name):
        if self.cuda:
            torch.cuda.synchronize()
        t = time.perf_counter()
        yield
        if self.cuda:
            torch.cuda.synchronize()
        self[name] = self.get(name, 0.0) + time.perf_counter() - t


def _save(path, obj) -> None:
    """Atomic torch.save: a checkpoint is never half written."""
    tmp = f"{path}.tmp-{os.getpid()}"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def reduce(x: torch.Tensor, how: str) -> torch.Tensor:
    return x.mean() if how == "mean" else x.sum()


def forward(nets: SNKNets, s1: dict, s2: dict, cfg: dict, timer=None) -> tuple[torch.Tensor, dict, dict]:
    """One evaluation of every output and loss term; returns (total loss, terms, outputs)."""
    k, tau, sim, red = cfg["k"], cfg["tau"], cfg["similarity"], cfg["reduction"]
    if timer is None:  # not `timer or ...`: a fresh Timers is an empty dict, hence falsy
        timer = Timers("cpu")
    s2, Q = posed_source(nets, s2, cfg)
    with timer("feature nets"):
        if cfg["features"] == "free":
            F1, F2 = nets.free1, nets.free2
        else:
            F1, F2 = nets.extractor(s1["input"], s1["ops"]), nets.extractor(s2["input"], s2["ops"])
    Phi1, Phi2 = s1["evecs"][:, :k], s2["evecs"][:, :k]
    with timer("fmap layer"):
        A1, A2 = Phi1.T @ (s1["mass"][:, None] * F1), Phi2.T @ (s2["mass"][:, None] * F2)
        ev1, ev2 = s1["evals"][:k], s2["evals"][:k]
        C12_0 = solve_fmap(A1, A2, ev1, ev2, cfg["lambda"], cfg["mask"], cfg["resolvent_gamma"])
        C21_0 = solve_fmap(A2, A1, ev2, ev1, cfg["lambda"], cfg["mask"], cfg["resolvent_gamma"])
    with timer("soft maps"):
        Pi21_0, Pi12_0 = soft_map(Phi2 @ C12_0, Phi1, tau, sim), soft_map(Phi1 @ C21_0, Phi2, tau, sim)
        C12, C21 = fmap_from_soft(Pi21_0, Phi1, Phi2, s2["mass"]), fmap_from_soft(Pi12_0, Phi2, Phi1, s1["mass"])
        Pi21, Pi12 = soft_map(Phi2 @ C12, Phi1, tau, sim), soft_map(Phi1 @ C21, Phi2, tau, sim)
    with timer("encoder"):
        latent = nets.latent if cfg["encoder"] == "latent" else nets.encoder(s1["xyz"], s1["ops"]).max(dim=0).values
    with timer("decoder"):
        X3, R, t = nets.decoder(s2["xyz"], latent, s2["ops"], s2["faces"])
    X1 = s1["xyz"]
    terms = {}
    with timer("losses"):
        I = torch.eye(k, dtype=X1.dtype, device=X1.device)
        if cfg["w_mse"]:
            if cfg["recon_loss"] == "chamfer":
                d = torch.cdist(X3, X1) ** 2
                terms["mse"] = d.min(1).values.mean() + d.min(0).values.mean()
            else:
                terms["mse"] = reduce((Pi21 @ X1 - X3) ** 2, red)
        if cfg["w_fmap"]:
            terms["fmap"] = sum(reduce((P - I) ** 2, red) for P in (C12 @ C21, C21 @ C12, C12.T @ C12, C21.T @ C21))
        if cfg["w_cycle"]:
            terms["cycle"] = reduce((Pi12 @ (Pi21 @ X1) - X1) ** 2, red)
    with timer("primo"):
        if cfg["w_primo"] and R is not None:
            terms["primo"] = primo_energy(s2["xyz"], s2["normals"], R, t, s2["edges"], cfg["primo_h"])
        if cfg["w_arap"]:
            terms["arap"] = arap_energy(s2["xyz"], X3, s2["ring"])
    total = sum(cfg[f"w_{name}"] * value for name, value in terms.items())
    return total, terms, {"X3": X3, "C12": C12, "C21": C21, "Q": Q}


def adam(params: list, lr: float, device: torch.device) -> torch.optim.Adam:
    """Fused Adam (one kernel over all parameters: 10 -> 3 ms a step at 500 vertices on this CPU) where
    this torch build has it (CPU from torch 2.4), the plain one elsewhere."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=device.type in ("cpu", "cuda"))
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


def pose_record(Q: np.ndarray) -> dict:
    """The fit's own rigid turn at its best iteration (row vectors: the source is x @ Q), and its angle."""
    from eval.align import rotation_angle

    return {"pose_rotation": np.asarray(Q, dtype=float).tolist(), "pose_turn_deg": rotation_angle(Q)}


def param_groups(nets: SNKNets, cfg: dict) -> list:
    """The networks at the fit's learning rate; the source's rigid turn, where on, at `pose_lr`."""
    rest = [p for name, p in nets.named_parameters() if name != "pose"]
    return [{"params": rest}] + ([{"params": [nets.pose], "lr": float(cfg["pose_lr"])}] if hasattr(nets, "pose") else [])


def warm_optimiser_import() -> None:
    """The first optimiser a process builds imports torch._dynamo (3.5 s on this machine): a cost of the
    process, like `import torch`, paid here before the first pair (the `snk` matchers' warm-up)."""
    t = torch.zeros(1, requires_grad=True)
    torch.optim.Adam([t], lr=1e-3)


@contextmanager
def torch_threads(n: int):
    """Run the block on n intra-op threads. On one thread the fit is bit-for-bit reproducible: with
    several, torch's parallel reductions add in an order that depends on the thread count, and the fit
    amplifies the rounding difference into another solution."""
    old = torch.get_num_threads()
    torch.set_num_threads(max(1, int(n)))
    try:
        yield
    finally:
        torch.set_num_threads(old)


def fit_pair(shape1: dict, shape2: dict, cfg: dict, progress: bool | None = None, timers: Timers | None = None,
             checkpoint: str | os.PathLike | None = None, checkpoint_every: int = 25,
             snapshots: tuple[int, ...] = ()) -> dict:
    """Optimise the networks on one pair; returns the lowest-loss outputs and the loss curves.

    With `checkpoint`, the whole state (networks, optimiser, random generators, curves, best outputs)
    is saved there every `checkpoint_every` iterations, and a run that finds a checkpoint of the same
    configuration continues from it: an interrupted hour-long pair loses at most those iterations.
    `snapshots`: iteration counts at which the lowest-loss outputs so far are also returned (for
    benchmarks of how many iterations a result needs).
    """
    with torch_threads(cfg.get("threads", 1)):
        return _fit_pair(shape1, shape2, cfg, progress, timers, checkpoint, checkpoint_every, snapshots)


def _fit_pair(shape1, shape2, cfg, progress, timers, checkpoint, checkpoint_every, snapshots) -> dict:
    from tqdm.auto import tqdm

    device = torch.device(cfg["device"])
    dtype = {"float32": torch.float32, "float64": torch.float64}[cfg["dtype"]]
    torch.manual_seed(int(cfg["seed"]))
    np.random.seed(int(cfg["seed"]))
    t0 = time.perf_counter()
    s1, s2 = shape_tensors(shape1, cfg, device, dtype), shape_tensors(shape2, cfg, device, dtype)
    nets = SNKNets(cfg, s1["input"].shape[1], len(s1["xyz"]), len(s2["xyz"])).to(device=device, dtype=dtype)
    nets.train()
    opt = adam(param_groups(nets, cfg), cfg["lr"], device)
    setup_s = time.perf_counter() - t0
    if progress is None:
        progress = os.environ.get("SNK_BENCH_QUIET") != "1"
    state = {"curves": {name: [] for name in ("total", *LOSS_TERMS)}, "best": {"loss": float("inf"), "iteration": -1},
             "since_best": 0, "next": 0, "loop_s": 0.0}
    ckpt_cfg = {k: v for k, v in cfg.items() if k not in ("device", "iterations")}  # a larger budget continues
    if checkpoint and os.path.isfile(checkpoint):
        saved = torch.load(checkpoint, map_location=device, weights_only=False)
        if saved.get("cfg") == ckpt_cfg:
            nets.load_state_dict(saved["nets"])
            opt.load_state_dict(saved["opt"])
            torch.set_rng_state(saved["torch_rng"])
            np.random.set_state(saved["numpy_rng"])
            state = saved["state"]
    timer = timers if timers is not None else Timers(device, sync=False)
    curves = state["curves"]
    t_loop = time.perf_counter()
    bar = tqdm(range(state["next"], cfg["iterations"]), desc="snk", unit="it", leave=False, disable=not progress,
               initial=state["next"], total=cfg["iterations"])
    it = state["next"] - 1
    stopped = state["since_best"] >= cfg["patience"]
    taken = {}
    for it in bar:
        if stopped:
            break
        opt.zero_grad(set_to_none=True)
        loss, terms, out = forward(nets, s1, s2, cfg, timer)
        with timer("backward"):
            loss.backward()
        with timer("optimiser"):
            opt.step()
        value = float(loss.detach())
        if not np.isfinite(value):
            raise FloatingPointError(f"SNK loss became {value} at iteration {it}")
        curves["total"].append(value)
        for name in LOSS_TERMS:
            curves[name].append(float(terms[name].detach()) if name in terms else None)
        if value < state["best"]["loss"]:
            state["best"] = {"loss": value, "iteration": it, "X3": out["X3"].detach().cpu().numpy(),
                             "C12": out["C12"].detach().cpu().numpy()}
            if out["Q"] is not None:
                state["best"]["pose_rotation"] = out["Q"].detach().cpu().numpy()
            state["since_best"] = 0
        else:
            state["since_best"] += 1
        if it % 10 == 0:
            bar.set_postfix(loss=f"{value:.4g}", best=state["best"]["iteration"])
        stopped = state["since_best"] >= cfg["patience"]
        if it + 1 in snapshots:
            taken[it + 1] = {k: state["best"][k] for k in ("X3", "C12", "iteration", "loss")}
        if checkpoint and ((it + 1) % checkpoint_every == 0 or stopped or it + 1 == cfg["iterations"]):
            state["next"] = it + 1
            state["loop_s_total"] = state["loop_s"] + time.perf_counter() - t_loop
            _save(checkpoint, {"cfg": ckpt_cfg, "nets": nets.state_dict(), "opt": opt.state_dict(),
                               "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(),
                               "state": {**state, "loop_s": state["loop_s_total"]}})
        if stopped:
            break
    best = state["best"]
    bar.close()
    loop_s = state["loop_s"] + time.perf_counter() - t_loop
    iterations = len(curves["total"])
    info = {"iterations": iterations, "best_iteration": best["iteration"], "best_loss": best["loss"],
            "seconds_per_iteration": loop_s / max(iterations, 1), "setup_s": setup_s, "loop_s": loop_s,
            "device": str(device), "threads": torch.get_num_threads(),
            **(pose_record(best["pose_rotation"]) if "pose_rotation" in best else {}),
            "stage_s": {k: round(v, 3) for k, v in timer.items()},  # this process's iterations only
            "loss_curve": {k: v for k, v in curves.items() if any(x is not None for x in v)}}
    if device.type == "cuda":
        info["cuda_peak_mb"] = torch.cuda.max_memory_allocated(device) / 2**20
    return {"X3": best["X3"], "C12": best["C12"], "info": info, "snapshots": taken}
