"""Does the data teach? A GP-net+ learning curve on homegrasp data against the model-free baseline.

One command, resumable (every step is skipped when its output is there for the same arguments;
the dataset and the evaluations are engine roots, so their committed units are skipped too):

1. **data**: ``homegrasp run --preset P --split all`` into ``ROOT/data-P`` with as many train scenes
   as it takes to hold the largest N images (``scenes.scenes_per_split`` is not fingerprinted:
   growing it adds scenes, re-runs nothing) and ``--val-scenes`` validation scenes;
2. **train**: per N, ``homegrasp train-gpnetplus`` on the first N train images (nested sets, sorted
   shard order) for the same fixed budget (``--steps`` Adam steps of ``--batch`` crops), writing
   ``ROOT/train-P/n<N>/`` (checkpoint.npz, log.json, log.png: loss per head per step, validation loss
   per epoch); and ``--steps 0`` for ``untrained/`` (random weights of the same architecture);
3. **evaluate**: ``homegrasp evaluate --preset sim-<setup>`` into ``ROOT/eval-<setup>`` for
   ``oracle``, ``label-maps`` (the oracle's grasps as GP-net+ maps through the network's decoding: a
   perfectly trained network, ``bench/label_maps.py``), ``antipodal-depth``, every checkpoint and the
   untrained network, on the same held-out scenes (test-split objects; domestic: test-split furniture);
4. **report**: one JSON line and one summary line: GSR, CR, VCR, Γ with 95 % bootstrap CIs per N
   and per baseline, outcome shares, proposals per attempt, stop reasons, training CPU-s per N,
   and ``bar_met``: at the largest N on sim-tabletop the trained network's GSR CI lies entirely
   above antipodal-depth's; ``bar_met_with_depth_check`` the same with both run with the depth
   collision check (``--depth-check-thickness``: the ``+check`` rows, the untrained net's too). ``ROOT/learnability.json`` and ``ROOT/learning_curve.png`` keep them.

Defaults fit a 2-core machine (the smallest N's bench in well under 90 minutes of CPU):

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/learnability.py --root bench/results/learnability

The thesis-scale recipe for a GPU machine is in training/README.md ("Learning curve").
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import resource
from dataclasses import dataclass
from pathlib import Path

from homegrasp.pipeline.io.evaluation import read_eval_scene, read_trials
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import load_config
from homegrasp.stages.evaluation.metrics import metrics
from homegrasp.stages.evaluation.proposers.base import proposer_slug
from homegrasp.stages.evaluation.proposers.depth_collision import THICKNESS_M
from homegrasp.training.gpnetplus_model import load_validation_items, read_train_log
from homegrasp.training.loader import GraspDataset

BASELINES = ("oracle", "label-maps", "antipodal-depth")
CHECKED = "+check"  # label suffix of a proposer run with the depth collision check (``depth_check``)
REPO = Path(__file__).resolve().parents[1]
# a perfectly trained GP-net+, named relative to the repository (the evaluations run there): the
# evaluation unit keys (proposer_slug hashes the spec) do not depend on where the repository sits
LABEL_MAPS = "bench/label_maps.py:make_proposer"
TRIALS_STAGE = "evaluation.trials"
SCENES_STAGE = "evaluation.scenes"
DATA_STAGES = "objects.prepare,objects.grasps,furniture.annotate,objects.select,scenes.simulate"  # no balanced views


@dataclass(frozen=True)
class Budget:
    """The training budget every N gets (``homegrasp train-gpnetplus`` options)."""

    steps: int = 400
    batch: int = 8
    crop: int = 128
    widths: str = "16,32,64,64"
    lr: float = 0.001
    val_images: int = 8
    seed: int = 0
    val_split: str = "val"
    subset_seed: int | None = 0   # the N images: the first N of a permutation of the train split (nested)
    uniform_crops: float = 0.25   # share of crops anywhere in the image (training.augment)
    norm: str = "batch"           # U-Net normalisation (training.gpnetplus_model.build_unet)

    def options(self) -> list[str]:
        return ["--steps", str(self.steps), "--batch", str(self.batch), "--crop", str(self.crop), "--widths",
                self.widths, "--norm", self.norm, "--lr", str(self.lr), "--val-images", str(self.val_images), "--seed", str(self.seed),
                "--val-split", self.val_split, "--uniform-crops", str(self.uniform_crops),
                *(["--subset-seed", str(self.subset_seed)] if self.subset_seed is not None else [])]


def _cpu_s() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def hg(*args: str, log: Path) -> float:
    """Run ``homegrasp ARGS`` in this process (the command's own function, through its typer app) with
    its output appended to ``log``; returns the CPU seconds it took (this process and its workers).
    A failed command raises with the log's tail."""
    import typer

    from homegrasp.cli.app import app

    cpu0 = _cpu_s()
    with log.open("a") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        print("$ homegrasp " + " ".join(args), flush=True)
        try:
            code = typer.main.get_command(app).main(list(args), prog_name="homegrasp", standalone_mode=False)
        except SystemExit as exc:  # pragma: no cover - typer/click exit paths
            code = exc.code
        code = int(code or 0)
    if code != 0:
        tail = log.read_text().splitlines()[-15:]
        raise RuntimeError(f"homegrasp {args[0]} failed ({code}):\n" + "\n".join(tail))
    return _cpu_s() - cpu0


def train_images(data: Path) -> int:
    try:
        return len(GraspDataset(str(data), "train"))
    except (FileNotFoundError, ValueError):
        return 0


def make_data(root: Path, preset: str, images: int, val_scenes: int, workers: int, extra_sets: list[str],
              log: Path) -> dict:
    """Grow ``ROOT/data-<preset>`` until its train split holds ``images`` images; returns its summary.
    A tabletop preset (one with a ``tabletop`` section) has as many images as its objects, stable poses
    and ``tabletop.images_per_pose`` give: its train and val splits are generated once each (the test
    split's objects are sim-tabletop's, not generated)."""
    data = root / f"data-{preset}"
    set_args = [a for s in extra_sets for a in ("--set", s)]
    if load_config(preset).tabletop is not None:
        cpu = sum(hg("run", "--preset", preset, "--out", str(data), "--split", split, "--workers", str(workers),
                     "--stages", DATA_STAGES, *set_args, log=log) for split in ("train", "val"))
        return {"root": str(data), "train_images": train_images(data),
                "val_images": len(GraspDataset(str(data), "val")), "cpu_s_this_run": round(cpu, 1)}
    scenes, cpu = max(1, math.ceil(images / 60)), 0.0
    while True:
        sets = [f"scenes.scenes_per_split={{train: {scenes}, val: {val_scenes}, test: 0}}"]
        cpu += hg("run", "--preset", preset, "--out", str(data), "--split", "all", "--workers", str(workers),
                  "--stages", DATA_STAGES, *[a for s in sets for a in ("--set", s)], *set_args, log=log)
        have = train_images(data)
        if have >= images or scenes >= 10 * max(1, math.ceil(images / 10)):
            break
        per_scene = max(1.0, have / scenes)
        scenes += max(1, math.ceil((images - have) / per_scene))
    return {"root": str(data), "train_scenes": scenes, "train_images": have,
            "val_images": len(GraspDataset(str(data), "val")), "cpu_s_this_run": round(cpu, 1)}


def train(root: Path, preset: str, data: Path, n: int | None, budget: Budget, device: str, log: Path) -> dict:
    """Train (``n`` images; None: the untrained network) unless ``train.json`` already holds these arguments."""
    out = root / f"train-{preset}" / (f"n{n}" if n else "untrained")
    out.mkdir(parents=True, exist_ok=True)
    args = ["train-gpnetplus", str(data), "-o", str(out / "checkpoint.npz"), "--device", device]
    if n:
        args += ["--images", str(n), "--log", str(out / "log.json"), *budget.options()]
    else:
        args += ["--images", "1", "--steps", "0", "--val-images", "0", "--widths", budget.widths,
                 "--norm", budget.norm, "--seed", str(budget.seed)]
    meta_path = out / "train.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("args") == args and (out / "checkpoint.npz").exists():
            return meta
    cpu = hg(*args, log=log)
    meta = {"args": args, "images": n or 0, "checkpoint": str(out / "checkpoint.npz"), "cpu_s_process": round(cpu, 1)}
    if n:
        tl = read_train_log(out / "log.json")
        meta.update(cpu_s_train_loop=round(tl["cpu_s"], 1), epochs=len(tl["epochs"]),
                    final_train=tl["epochs"][-1]["train"], final_val=tl["epochs"][-1]["val"])
        plot_train_log(tl, out / "log.png", f"N = {n}")
    meta_path.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return meta


def plot_train_log(tl: dict, path: Path, title: str) -> None:
    """Loss per head per step (running mean over 20 steps) and the validation loss per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, name, weight in (("step_success", "λ_succ·L_succ", 100.0), ("step_negative", "λ_neg·L_neg", 1.0),
                              ("step_config", "λ_config·L_config", 2.0), ("step_loss", "total", 1.0)):
        y = weight * np.asarray(tl[key], dtype=float)
        k = min(20, len(y))
        if k:
            axes[0].plot(np.convolve(y, np.ones(k) / k, mode="valid"), label=name)
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("training loss (per crop)")
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    ep = [e for e in tl["epochs"] if e["val"]]
    x = [e["epoch"] + 1 for e in ep]
    for key, name, weight in (("success", "λ_succ·L_succ", 100.0), ("negative", "λ_neg·L_neg", 1.0),
                              ("config", "λ_config·L_config", 2.0), ("loss", "total", 1.0)):
        axes[1].plot(x, [weight * e["val"][key] for e in ep], marker="o", label=name)
    axes[1].set_xlabel("epoch")
    axes[1].set_ylabel("validation loss (per full image)")
    axes[1].set_yscale("log")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"GP-net+ training, {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def label_diagnostics(checkpoint: str, items: list[dict], threshold: float = 0.29, nms_px: int = 11,
                      top: int = 5, depth_range: tuple[float, float] = (0.2, 1.5)) -> dict:
    """What the network predicts on full validation images, against their labels: per image its ``top``
    best NMS peaks with ĝc >= ``threshold`` (the proposer's selection) sorted by where they fall (a
    successful grasp pixel within 2 px, a tested failure, background, an object pixel without a label);
    the mean ĝc on success / failure / background pixels; and at success pixels the angular distance
    a(r, r̂) (eq. 5.3, 0 = same rotation, 1 = 90°) and |ν - ν̂|."""
    import numpy as np
    from scipy.ndimage import binary_dilation, maximum_filter

    from homegrasp.training.gpnetplus_model import load_checkpoint, predict_maps

    net = load_checkpoint(checkpoint)
    where = {"success": 0, "failure": 0, "background": 0, "unlabelled": 0}
    gc_at: dict[str, list[float]] = {"success": [], "failure": [], "background": []}
    ang, dw, peaks_per_image = [], [], []
    for it in items:
        gc, q, nu = predict_maps(net, it["input"])
        succ, neg = it["success"], it["negative"]
        labelled = np.any(it["quat"] != 0, axis=0)
        fail = neg & labelled
        bg = neg & ~labelled
        gc_at["success"] += gc[succ].tolist()
        gc_at["failure"] += gc[fail].tolist()
        gc_at["background"] += gc[bg][:: max(1, int(bg.sum()) // 2000 or 1)].tolist()
        g = np.where((it["depth"] >= depth_range[0]) & (it["depth"] <= depth_range[1]), gc, 0.0)  # as the proposer
        pk = (g >= threshold) & (g == maximum_filter(g, size=nms_px, mode="constant"))
        v, u = np.nonzero(pk)
        peaks_per_image.append(len(v))
        order = np.argsort(-g[v, u], kind="stable")[:top]
        near_s = binary_dilation(succ, iterations=2)
        near_f = binary_dilation(fail, iterations=2)
        for y, x in zip(v[order], u[order]):
            key = ("success" if near_s[y, x] else "failure" if near_f[y, x] else "background" if bg[y, x]
                   else "unlabelled")
            where[key] += 1
        if succ.any():
            dot = np.abs(np.sum(it["quat"][:, succ] * q[:, succ], axis=0))
            ang += ((2 / np.pi) * np.arccos(np.clip(dot, 0, 1))).tolist()
            dw += np.abs(it["width"][succ] - nu[succ]).tolist()
    total = max(1, sum(where.values()))
    return {"top_peaks_at": {k: v / total for k, v in where.items()}, "top_peaks": sum(where.values()),
            "peaks_per_image": float(np.mean(peaks_per_image)) if peaks_per_image else None,
            "mean_gc": {k: (float(np.mean(v)) if v else None) for k, v in gc_at.items()},
            "success_pixels": len(ang), "mean_angular_distance": float(np.mean(ang)) if ang else None,
            "mean_width_error": float(np.mean(dw)) if dw else None, "images": len(items)}


def repo_path(path: str | Path) -> str:
    """``path`` relative to the repository when it lies inside it (the default ``--root``), else absolute: the
    evaluations run in the repository, and a proposer's options are hashed into its unit keys."""
    p = Path(path).resolve()
    return str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)


def attempt_geometry(logs: list) -> dict:
    """Where the executed grasps are (world frame: the floor is z = 0): the TCP height above the floor
    (median, 10th percentile and the share below 5 mm) and the approach inclination β (angle between the
    approach axis and straight down, degrees), over the attempts that executed a proposal."""
    import numpy as np

    z, beta = [], []
    for lg in logs:
        for a in lg.attempts:
            if a.proposal is None:
                continue
            T = np.asarray(a.T_world_cam) @ np.asarray(a.proposal.T_cam_grasp)
            z.append(T[2, 3])
            beta.append(np.degrees(np.arccos(np.clip(-T[2, 2], -1.0, 1.0))))
    if not z:
        return {"executed": 0}
    z_mm = 1000 * np.asarray(z)
    return {"executed": len(z), "tcp_height_mm_median": round(float(np.median(z_mm)), 1),
            "tcp_height_mm_p10": round(float(np.percentile(z_mm, 10)), 1),
            "tcp_below_5mm_share": round(float(np.mean(z_mm < 5.0)), 3),
            "approach_beta_deg_median": round(float(np.median(beta)), 1)}


def proposers(trained: dict[int, dict], untrained: dict, thickness_m: float | None = THICKNESS_M
              ) -> dict[str, tuple[str, dict]]:
    """label -> (proposer spec, options) of everything the bench evaluates, in the order it evaluates them
    (what the bar needs first: antipodal-depth and the largest N, then the untrained net, the oracle, the
    oracle's labels through the GP-net+ decoding (``label_maps.py``: a perfectly trained network) and the
    smaller N). With ``thickness_m`` also antipodal-depth, the largest N and the untrained net with the
    depth collision check (``<label>+check``: ``depth_check`` at that thickness, the same for all three)."""
    nets = {f"n{n}": ("gpnetplus", {"checkpoint": repo_path(meta["checkpoint"])}) for n, meta in sorted(trained.items())}
    labels = sorted(nets, key=lambda k: -int(k[1:]))
    out: dict[str, tuple[str, dict]] = {"antipodal-depth": ("antipodal-depth", {})}
    if labels:
        out[labels[0]] = nets[labels[0]]
    out["untrained"] = ("gpnetplus", {"checkpoint": repo_path(untrained["checkpoint"])})
    if thickness_m is not None:
        check = {"depth_check": True, "depth_check_thickness_m": float(thickness_m)}
        for label in ["antipodal-depth", *labels[:1], "untrained"]:
            spec, options = out[label]
            out[f"{label}{CHECKED}"] = (spec, {**options, **check})
    out["oracle"] = ("oracle", {})
    out["label-maps"] = (LABEL_MAPS, {})
    out.update({k: nets[k] for k in labels[1:]})
    return out


def evaluate(root: Path, setup: str, scenes: int, workers: int, props: dict[str, tuple[str, dict]], log: Path,
             extra_sets: list[str]) -> dict:
    ev = root / f"eval-{setup}"
    cpu = 0.0
    with contextlib.chdir(REPO):  # the proposer specs and checkpoints are named relative to the repository
        for spec, options in props.values():
            opts = [a for k, v in options.items() for a in ("--option", f"{k}={v}")]
            cpu += hg("evaluate", "--preset", f"sim-{setup}", "--proposer", spec, *opts, "--scenes", str(scenes),
                      "--workers", str(workers), "--out", str(ev), *[a for s in extra_sets for a in ("--set", s)],
                      log=log)
    # every proposer on exactly the scenes of this bench (a root may hold more of some proposers)
    store = open_store(ev)
    scene_ids = [f"scene-{i:05d}" for i in range(scenes)]
    groups = {k: f"n={read_eval_scene(store.unit_dir(SCENES_STAGE, k)).n_objects_requested}"
              for k in scene_ids if k in set(store.committed_keys(SCENES_STAGE))}
    committed = set(store.committed_keys(TRIALS_STAGE))
    out: dict = {"root": str(ev), "cpu_s_this_run": round(cpu, 1), "scenes": scenes}
    for label, (spec, options) in props.items():
        slug = proposer_slug(spec, options)
        logs = [read_trials(store.unit_dir(TRIALS_STAGE, f"{slug}.{k}")) for k in scene_ids
                if f"{slug}.{k}" in committed]
        if not logs:
            out[label] = None
            continue
        m = metrics(logs)
        attempts = [a for lg in logs for a in lg.attempts]
        out[label] = {
            "slug": slug, "scenes": m.scenes, "objects": m.objects, "visible_objects": m.visible_objects,
            "attempts": m.attempts, "successes": m.successes, "cleared": m.cleared,
            **{k: {"value": getattr(m, k).value, "ci": [getattr(m, k).ci_low, getattr(m, k).ci_high]}
               for k in ("gsr", "cr", "vcr", "fitness")},
            "attempt_shares": m.attempt_shares, "failure_shares": m.failure_shares, "stop_reasons": m.stop_reasons,
            "proposals_per_view": (sum(a.n_proposals for a in attempts) / len(attempts)) if attempts else None,
            "attempts_per_scene": m.attempts / m.scenes if m.scenes else None,
            "proposals_per_scene": sum(a.n_proposals for a in attempts) / m.scenes if m.scenes else None,
            "geometry": attempt_geometry(logs),
            "by_group": {}}
        for g in sorted(set(groups.values())):
            gm = metrics([lg for lg in logs if groups.get(lg.scene_id) == g])
            out[label]["by_group"][g] = {"scenes": gm.scenes, "attempts": gm.attempts, "gsr": gm.gsr.value,
                                         "cr": gm.cr.value, "fitness": gm.fitness.value}
    return out


def bar(tabletop: dict, largest: str, suffix: str = "") -> bool | None:
    """GSR CI of the largest N entirely above antipodal-depth's (None when either is undefined); with
    ``suffix`` (``CHECKED``) both as run with the depth collision check."""
    net, base = tabletop.get(largest + suffix), tabletop.get("antipodal-depth" + suffix)
    if not net or not base or None in (net["gsr"]["ci"][0], base["gsr"]["ci"][1]):
        return None
    return bool(net["gsr"]["ci"][0] > base["gsr"]["ci"][1])


def plot_curve(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    setups = [s for s in ("tabletop", "domestic") if s in result["evaluation"]]
    fig, axes = plt.subplots(1, len(setups) * 2, figsize=(5 * len(setups) * 2, 3.6), squeeze=False)
    ns = result["images"]
    for j, setup in enumerate(setups):
        ev = result["evaluation"][setup]
        for k, metric in enumerate(("gsr", "fitness")):
            ax = axes[0, 2 * j + k]
            pts = [(n, ev[f"n{n}"][metric]) for n in ns if ev.get(f"n{n}") and ev[f"n{n}"][metric]["value"] is not None]
            if pts:
                x = [p[0] for p in pts]
                y = [p[1]["value"] for p in pts]
                lo = [p[1]["value"] - p[1]["ci"][0] for p in pts]
                hi = [p[1]["ci"][1] - p[1]["value"] for p in pts]
                ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label="GP-net+ (trained)")
            checked = [(n, ev[f"n{n}{CHECKED}"][metric]) for n in ns
                       if ev.get(f"n{n}{CHECKED}") and ev[f"n{n}{CHECKED}"][metric]["value"] is not None]
            for n, e in checked:
                ax.errorbar([n], [e["value"]], yerr=[[e["value"] - e["ci"][0]], [e["ci"][1] - e["value"]]], marker="s",
                            capsize=3, color="tab:purple", label="GP-net+ (trained) + depth check")
            for label, colour in (("antipodal-depth", "tab:red"), ("antipodal-depth" + CHECKED, "tab:pink"),
                                  ("oracle", "tab:green"), ("label-maps", "tab:olive"), ("untrained", "tab:grey")):
                e = ev.get(label)
                if e and e[metric]["value"] is not None:
                    ax.axhline(e[metric]["value"], color=colour, label=label)
                    if None not in e[metric]["ci"]:
                        ax.axhspan(*e[metric]["ci"], color=colour, alpha=0.15)
            ax.set_xscale("log")
            ax.set_xlabel("training images N")
            ax.set_ylabel({"gsr": "GSR", "fitness": "Γ"}[metric])
            ax.set_ylim(0, 1)
            ax.set_title(f"sim-{setup}")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fmt(e: dict | None, metric: str) -> str:
    if not e or e[metric]["value"] is None:
        return "-"
    lo, hi = e[metric]["ci"]
    return f"{e[metric]['value']:.2f} [{lo:.2f}, {hi:.2f}]"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=Path("bench/results/learnability"))
    ap.add_argument("--preset", default="default", help="Training data preset (default, domestic, gpnet-tabletop).")
    ap.add_argument("--images", default="115,230,460", help="Training set sizes N (nested), comma-separated.")
    ap.add_argument("--val-scenes", type=int, default=1)
    ap.add_argument("--data-set", action="append", default=[], help="Extra --set of the dataset run.")
    ap.add_argument("--setups", default="tabletop", help="tabletop[,domestic]")
    ap.add_argument("--scenes", type=int, default=40, help="sim-tabletop scenes.")
    ap.add_argument("--domestic-scenes", type=int, default=10)
    ap.add_argument("--domestic-set", action="append", default=["scenes.drop.max_objects=8"],
                    help="Extra --set of the sim-domestic evaluation (default caps the drop at 8 objects).")
    ap.add_argument("--steps", type=int, default=Budget.steps)
    ap.add_argument("--batch", type=int, default=Budget.batch)
    ap.add_argument("--crop", type=int, default=Budget.crop)
    ap.add_argument("--widths", default=Budget.widths)
    ap.add_argument("--lr", type=float, default=Budget.lr)
    ap.add_argument("--val-images", type=int, default=Budget.val_images)
    ap.add_argument("--seed", type=int, default=Budget.seed)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="Where the network trains.")
    ap.add_argument("--depth-check-thickness", type=float, default=THICKNESS_M,
                    help="Also evaluate antipodal-depth, the largest N and the untrained net with the depth "
                         "collision check at this thickness (m; the '+check' rows); a negative value: not.")
    args = ap.parse_args(argv)
    root = args.root.resolve()
    root.mkdir(parents=True, exist_ok=True)
    log = root / "bench.log"
    ns = sorted({int(x) for x in args.images.split(",") if x.strip()})
    budget = Budget(args.steps, args.batch, args.crop, args.widths, args.lr, args.val_images, args.seed)
    data = make_data(root, args.preset, ns[-1], args.val_scenes, args.workers, args.data_set, log)
    have = data["train_images"]
    ns = [n for n in ns if n <= have] or [have]
    # the largest N first (the bar's): a bench cut short has it
    trained = {n: train(root, args.preset, Path(data["root"]), n, budget, args.device, log) for n in reversed(ns)}
    trained = dict(sorted(trained.items()))
    untrained = train(root, args.preset, Path(data["root"]), None, budget, args.device, log)
    props = proposers(trained, untrained, args.depth_check_thickness if args.depth_check_thickness >= 0 else None)
    val_items = load_validation_items(data["root"], budget.val_split, 16)
    diagnostics = {label: label_diagnostics(opts["checkpoint"], val_items)
                   for label, (spec, opts) in props.items() if spec == "gpnetplus" and not label.endswith(CHECKED)}
    result: dict = {"preset": args.preset, "images": ns, "budget": budget.__dict__, "device": args.device,
                    "data": data, "evaluation": {}, "val_diagnostics": diagnostics,
                    "training": {f"n{n}": {k: m.get(k) for k in ("cpu_s_train_loop", "cpu_s_process", "epochs",
                                                                   "final_train", "final_val")}
                                 for n, m in trained.items()},
                    "bootstrap": "percentile, 95 %, 1000 resamples over scenes"}
    for setup in [s.strip() for s in args.setups.split(",") if s.strip()]:
        n_scenes = args.scenes if setup == "tabletop" else args.domestic_scenes
        extra = [] if setup == "tabletop" else args.domestic_set
        result["evaluation"][setup] = evaluate(root, setup, n_scenes, args.workers, props, log, extra)
    tt = result["evaluation"].get("tabletop", {})
    result["bar_met"] = bar(tt, f"n{ns[-1]}") if tt else None
    result["bar_met_with_depth_check"] = bar(tt, f"n{ns[-1]}", CHECKED) if tt else None
    (root / "learnability.json").write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    plot_curve(result, root / "learning_curve.png")
    print(json.dumps(result, sort_keys=True))
    parts = []
    for setup, ev in result["evaluation"].items():
        cols = [f"{label} GSR {_fmt(ev.get(label), 'gsr')} CR {_fmt(ev.get(label), 'cr')} "
                f"Γ {_fmt(ev.get(label), 'fitness')}" for label in [*BASELINES, "untrained", *[f"n{n}" for n in ns],
                                                                    *[k for k in ev if k.endswith(CHECKED)]]
                if ev.get(label) is not None]
        parts.append(f"sim-{setup}: " + "; ".join(cols))
    cpu = ", ".join(f"N={n}: {m.get('cpu_s_train_loop')} CPU-s" for n, m in trained.items())
    diag = ", ".join(f"{k}: {v['top_peaks_at']['success']:.2f} of top peaks on successes, a = "
                     f"{v['mean_angular_distance'] if v['mean_angular_distance'] is None else round(v['mean_angular_distance'], 2)}"
                     for k, v in diagnostics.items())
    print("learnability: " + " | ".join(parts) + f" | training {cpu} | val {diag} | bar_met {result['bar_met']}"
          f" | with the depth check {result['bar_met_with_depth_check']}")
    return result


if __name__ == "__main__":
    main()
