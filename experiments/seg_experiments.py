"""Reproduce the cane-segmentation results of thesis Ch. 4 on generated vines.

Two steps::

    # 1. a labelled set: left images + class maps of generated, rendered vines
    python experiments/seg_experiments.py make-data --out data/generated/seg_vines --vines 36
    #    (the test vines again at the sensor's full size, for Fig. 4.8 with multi-pixel canes:
    #    make-data --out data/generated/seg_vines_test4x --scale 4 --vine-seeds 1033, then
    #    phenoskel seg eval data/generated/seg_vines_test4x --split all)

    # 2. Fig. 4.5 (four models), Fig. 4.7 (augmentation ablation), the UNet's data-size curve
    #    (16 / 32 / 64 / all training images), Table 4.1 (per-class F1 of the best model) and
    #    Fig. 4.8 (dilation for precision); JSON + Markdown + PNG under --out
    python experiments/seg_experiments.py run --data data/generated/seg_vines --out results/seg

``run`` trains every configuration of the comparisons once per seed (``--seeds``, 3 by
default) in the thesis's data regime (``--train-images 64`` of the train split, spread over its
vines; validation and test splits the same for every run), each for the whole ``--epochs``
schedule, whose learning rate decays to zero; the checkpoint kept is the best validation one,
and a run has settled when its last ``SETTLED_VALIDATIONS`` validations lie within
``SETTLED_SPREAD`` macro-F1. (``--patience N`` stops a run after N validations without a new
best instead; with a 20-epoch patience, runs whose validation still swung by 0.1-0.2 stopped
at epoch 40-50 while their twins of another seed reached 0.95 later.) Every run is resumable
and named by its config, so a later call (another session, another machine with ``--device
cuda``) continues what an earlier one started and trains a config shared by two studies once;
``--records`` keeps finished runs in git (see ``run``). Each study writes a JSON of every
run, of each configuration's mean, SD and 95 % interval over seeds and of its Welch tests
against the study's reference configurations, per-class and per-seed Markdown tables and a figure. Table
4.1 and Fig. 4.8 use ``--final-run``, a finished run of the default config (the one that
produced the shipped checkpoint), or else the best comparison run. All numbers are
on the test split (10 % of the images, by vine).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import json
import platform
import time
from pathlib import Path

import numpy as np

from phenoskel.segmentation import CANE, CLASS_NAMES
from phenoskel.segmentation.augment import AugmentConfig
from phenoskel.segmentation.data import find_labelled_images, split_by_vine
from phenoskel.segmentation.dilation import dilation_sweep, plot_dilation_sweep, rows_to_dicts
from phenoskel.segmentation.infer import predict_labelled
from phenoskel.atomic import write_json
from phenoskel.segmentation.metrics import save_figure, segmentation_scores, write_scores
from phenoskel.outputs import settings_hash
from phenoskel.segmentation.train import TrainConfig, load_checkpoint, resolve_device, train

MODEL_WIDTHS = {"unet": 8, "fcn": 8, "bisenet": 8, "segformer": 16}  # ~0.3-0.5 M parameters each
ABLATIONS = {  # Fig. 4.7: none, one augmentation at a time, all geometric (the default)
    "none": AugmentConfig.none(),
    "rotation": dataclasses.replace(AugmentConfig.none(), rotation=True),
    "resize": dataclasses.replace(AugmentConfig.none(), resize=True),
    "cutout": dataclasses.replace(AugmentConfig.none(), cutout=True),
    "photometric": dataclasses.replace(AugmentConfig.none(), photometric=True),
    "geometric": AugmentConfig(),
}


def make_data(out: Path, *, vines: int, positions: int, seed: int, scale: int = 1, vine_seeds: list[int] | None = None) -> None:
    """Render ``vines`` generated vines and write images/ + labels/ (left camera of each frame).

    ``scale`` multiplies the default 612 x 512 image size (2: 1224 x 1024, 4: the sensor's
    2448 x 2048). ``vine_seeds`` renders exactly those vines instead of seeds ``seed`` ..
    ``seed + vines - 1``; each keeps the lighting it has in the full set, so a test split can be
    rendered again at a higher resolution.
    """
    import cv2

    from phenoskel.progress import track
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine

    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    base = SliderRigConfig()
    rig = SliderRigConfig(positions=positions, width=base.width * scale, height=base.height * scale)
    offsets = range(vines) if vine_seeds is None else [v - seed for v in vine_seeds]
    for i in track(offsets, what="rendering vines"):
        name = f"vine{seed + i:04d}"
        if len(list((out / "labels").glob(f"{name}_*.png"))) == 2 * positions:
            continue  # already rendered by an earlier, interrupted call
        lighting = "day" if i % 3 == 2 else "night"  # Fig. 4.3: mostly flash at night, some daylight
        scan = scan_vine(generate_vine(seed=seed + i), rig, seed=seed + i, lighting=lighting, name=name)
        for frame in scan.frames:
            cv2.imwrite(str(out / "images" / f"{name}_{frame.name}.png"), cv2.cvtColor(frame.left, cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(out / "labels" / f"{name}_{frame.name}.png"), frame.class_map)
    write_json(out / "generation.json", {"vines": vines, "vine_seeds": vine_seeds, "positions": positions, "seed": seed, "scale": scale, "rig": dataclasses.asdict(rig)})


def run(
    data: Path, out: Path, *, epochs: int, crops_per_epoch: int, augment_crops_per_epoch: int, final_run: Path | None, parts: set[str],
    val_every: int = 1, seeds: tuple[int, ...] = (0,), train_images: int | None = None, patience: int | None = None,
    sizes: tuple[int | None, ...] = (16, 32, 64, None), device: str = "auto", records: Path | None = None,
    report_only: bool = False, augmentations: tuple[str, ...] = tuple(ABLATIONS),
) -> None:
    """Train and score every run of the parts asked for; each run is trained once per seed.

    A run's folder is named by its training config, so the same config in two studies (the
    UNet of Fig. 4.5 is the default augmentation of Fig. 4.7 and the 64-image point of the
    data-size curve) is trained once, and an interrupted call resumes every run it started.
    With ``records``, each finished run also leaves a small JSON there (its test scores, epochs,
    minutes); a run with a record is not trained again, so a folder of records kept in git
    carries the comparison across machines whose ``out`` folders are gone. ``report_only``
    trains nothing: the studies are written from the records alone, with the runs not yet
    recorded left out (and named). ``augmentations`` names the Fig. 4.7 runs (keys of
    ``ABLATIONS``). Each study also tests every configuration against its references by
    Welch's t-test over seeds: the UNet, Segformer and BiSeNet (so every pair of models); the
    geometric default and no augmentation; the ``train_images`` point.
    """
    if report_only and records is None:
        raise SystemExit("--report-only writes the studies from the records: pass --records DIR")
    out.mkdir(parents=True, exist_ok=True)
    samples = find_labelled_images(data)
    base = TrainConfig(epochs=epochs, crops_per_epoch=crops_per_epoch, val_every=val_every, train_images=train_images,
                       patience=patience, device=device)
    split = split_by_vine(samples, fractions=base.split_fractions, seed=base.split_seed)
    print(f"{len(samples)} images: {len(split.train)} train / {len(split.val)} val / {len(split.test)} test; "
          f"training on {train_images or len(split.train)} of the train split, seeds {list(seeds)}")
    cache: dict[str, dict] = {}

    def test_scores(name: str, run_dir: Path) -> dict:
        model, meta = load_checkpoint(run_dir / "model.pt")
        config = TrainConfig.from_dict(meta["train_config"])
        truths, predictions = predict_labelled(model, split.test, tile=config.val_tile, overlap=config.val_overlap)
        scores = segmentation_scores(truths, predictions)
        write_scores(scores, run_dir, stem="scores_test")
        history = json.loads((run_dir / "history.json").read_text())
        print(f"{name:>28}: test macro-F1 {scores.macro_f1:.3f} (present classes {scores.macro_f1_present:.3f}), "
              f"cane F1 {scores.f1[CANE]:.3f}, best epoch {history['best']['epoch']} of {history.get('epochs_run', len(history['history']))}")
        cache[name] = {"truths": truths, "predictions": predictions}
        return {"name": name, "config": meta["train_config"], "best_epoch": history["best"]["epoch"],
                "val_macro_f1": history["best"]["macro_f1"],
                "epochs_run": history.get("epochs_run", len(history["history"])),
                "settled": _plateaued(history["history"]),  # also for --patience: its stop says only that no new best came
                "test": scores.to_dict()}

    data_id = _data_id(samples)

    def train_one(name: str, seed: int, config: TrainConfig, run_dir: Path) -> dict:
        log = run_dir / "run.json"
        before = json.loads(log.read_text()) if log.is_file() else None  # a finished run's timing
        result = train(samples, run_dir, config=config)  # resumes or skips a finished run
        timed = _run_time(before, result.history)
        where = ({"device": before.get("device"), "host": before.get("host")} if before
                 else {"device": str(resolve_device(device)), "host": platform.node()})
        write_json(log, {"name": name, "seed": seed, **timed, **where})
        row = {**test_scores(f"{name} seed {seed}", run_dir), "name": name, "seed": seed, **timed,
               "run": run_dir.name, **where}
        if records is not None:
            write_json(records / f"{run_dir.name}.json", {**row, "data": data_id})
        return row

    def train_and_test(name: str, config: TrainConfig) -> list[dict]:
        rows = []
        for seed in seeds:
            seeded = dataclasses.replace(config, seed=seed)
            # the device is left out: a run started on a CPU continues on a GPU (and back)
            settings = {k: v for k, v in seeded.to_dict().items() if k != "device"}
            run_dir = out / "runs" / f"{config.model}-{settings_hash(settings)[:10]}"
            label = f"{name} seed {seed}"
            row = _read_record(records, run_dir.name, data_id)
            if row is not None:
                print(f"{label:>28}: recorded, test macro-F1 {row['test']['macro_f1']:.3f}")
            elif report_only:
                print(f"{label:>28}: not recorded, left out")
                continue
            else:
                with _run_lock(run_dir):  # a second call on the same --out waits instead of training it too
                    # the call waited for may have recorded it meanwhile
                    row = _read_record(records, run_dir.name, data_id) or train_one(name, seed, seeded, run_dir)
            rows.append({**row, "name": name, "seed": seed})
        return rows

    unet = dataclasses.replace(base, model="unet", width=MODEL_WIDTHS["unet"])
    results_by_name: dict[str, list[dict]] = {}
    # the UNet is Fig. 4.5's reference, Fig. 4.7's geometric run and the curve's default point;
    # an ablation call without it (say "none" alone, beside another call) does not wait for it
    if "models" in parts or "sizes" in parts or ("augment" in parts and "geometric" in augmentations):
        results_by_name["unet"] = train_and_test("unet", unet)
    if "models" in parts:
        for name in ("fcn", "bisenet", "segformer"):
            results_by_name[name] = train_and_test(name, dataclasses.replace(base, model=name, width=MODEL_WIDTHS[name]))
        _write_study(out / "fig4_5_models", [results_by_name[n] for n in ("unet", "fcn", "bisenet", "segformer")],
                     title=f"Fig. 4.5: the four models ({_regime(base)})", references=("unet", "segformer", "bisenet"))
    if "augment" in parts:
        studies = []
        ablation_base = dataclasses.replace(unet, crops_per_epoch=augment_crops_per_epoch)
        for name in augmentations:
            rows = train_and_test(f"augment_{name}", dataclasses.replace(ablation_base, augment=ABLATIONS[name]))
            studies.append([{**r, "name": name} for r in rows])
        _write_study(out / "fig4_7_augmentations", studies, title=f"Fig. 4.7: UNet augmentations ({_regime(ablation_base)})",
                     references=("geometric", "none"))
    if "sizes" in parts:
        studies = []
        for n in sizes:
            rows = train_and_test(f"images_{n or 'all'}", dataclasses.replace(unet, train_images=n))
            studies.append([{**r, "name": str(n or len(split.train))} for r in rows])
        _write_study(out / "data_size", studies, title=f"UNet test F1 by training images ({_regime(unet, images=False)})",
                     references=(str(train_images or len(split.train)),), line=True)
    if final_run is not None:
        results_by_name["final"] = [test_scores("final", final_run)]
    results_by_name = {n: rows for n, rows in results_by_name.items() if rows}
    if not results_by_name:
        return
    # the best configuration by its validation score (the test split only reports)
    best_name = "final" if final_run is not None else max(
        results_by_name, key=lambda n: np.mean([r["val_macro_f1"] for r in results_by_name[n]]))
    best = results_by_name[best_name][0]
    key = "final" if best_name == "final" else f"{best_name} seed {best['seed']}"
    table = {"run": best["name"] if best_name == "final" else key, "class_names": list(CLASS_NAMES),
             **{k: best["test"][k] for k in ("f1", "precision", "recall", "macro_f1", "macro_f1_present", "images")}}
    write_json(out / "table4_1_per_class_f1.json", table)
    print(f"Table 4.1 ({best_name}):")
    print("  ".join(f"{n:>10}" for n in CLASS_NAMES))
    print("  ".join(f"{f:>10.3f}" for f in best["test"]["f1"]))
    if "dilation" in parts:
        if key not in cache and (out / "runs" / best["run"] / "model.pt").is_file():
            test_scores(key, out / "runs" / best["run"])
        if key not in cache:
            print(f"Fig. 4.8 left out: {key} is only a record here (no checkpoint); pass --final-run RUN_FOLDER")
            return
        rows = dilation_sweep(cache[key]["truths"], cache[key]["predictions"])
        write_json(out / "fig4_8_dilation.json", {"run": key, "rows": rows_to_dicts(rows)})
        plot_dilation_sweep(rows, out / "fig4_8_dilation.png")
        for row in rows:
            label = f"{row.k} px" if row.k is not None else "original"
            print(f"  dilation {label:>8}: cane precision {row.precision_mean:.3f} +- {row.precision_std:.3f}, kept {row.kept_fraction:.3f}")


def _read_record(records: Path | None, run: str, data_id: dict) -> dict | None:
    """The recorded row of a finished run, or None; a record of another data set is an error."""
    path = None if records is None else records / f"{run}.json"
    if path is None or not path.is_file():
        return None
    row = json.loads(path.read_text())
    if row.get("data") != data_id:
        raise SystemExit(f"{path}: recorded on another data set ({row.get('data')}, this one is {data_id}); "
                         "pass another --records folder")
    return row


@contextlib.contextmanager
def _run_lock(run_dir: Path, *, poll_seconds: float = 30.0):
    """Hold an exclusive ``flock`` on ``run_dir/lock`` while training; wait while another call
    holds it. The kernel drops the lock of a killed call, and a copied folder carries none."""
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "lock", "a") as handle:
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                print(f"{run_dir.name}: trained by another call, waiting")
                time.sleep(poll_seconds)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _run_time(finished: dict | None, history: list[dict]) -> dict:
    """Wall and CPU minutes of a run's epochs, summed over every call that trained them (a killed
    call's epochs too), and how many epochs carry no time (trained before epochs were timed; their
    minutes are missing). A run already finished keeps the timing it was recorded with; records
    and ``run.json`` files without ``untimed_epochs`` were written before that key, by calls that
    timed the whole run."""
    if finished is not None:
        return {k: finished.get(k, 0 if k == "untimed_epochs" else None) for k in ("minutes", "cpu_minutes", "untimed_epochs")}
    return {"minutes": sum(h.get("seconds", 0.0) for h in history) / 60,
            "cpu_minutes": sum(h.get("cpu_seconds", 0.0) for h in history) / 60,
            "untimed_epochs": sum(1 for h in history if "seconds" not in h)}


def _data_id(samples: list) -> dict:
    """What a record is valid for: the images' count, names and size (the same vines at another
    ``--scale`` have the same names)."""
    from PIL import Image

    with Image.open(samples[0].image_path) as image:
        width, height = image.size
    return {"images": len(samples), "names": settings_hash({"names": sorted(s.name for s in samples)})[:10],
            "size": f"{width}x{height}"}


SETTLED_VALIDATIONS = 4  # 20 epochs at --val-every 5
SETTLED_SPREAD = 0.01


def _plateaued(history: list[dict]) -> bool:
    """True when the last ``SETTLED_VALIDATIONS`` validation macro-F1 lie within ``SETTLED_SPREAD``."""
    scores = [h["val_macro_f1"] for h in history if h["val_macro_f1"] is not None][-SETTLED_VALIDATIONS:]
    return len(scores) == SETTLED_VALIDATIONS and max(scores) - min(scores) <= SETTLED_SPREAD


def _regime(config: TrainConfig, *, images: bool = True) -> str:
    """The training regime of a study's title; ``images=False`` for a study that varies them."""
    count = "all" if config.train_images is None else config.train_images
    stop = f"until {config.patience} validations bring no new best" if config.patience else "the whole schedule"
    return (f"{count} training images, " if images else "") + f"at most {config.epochs} epochs x {config.crops_per_epoch} crops, {stop}"


def summarise(rows: list[dict]) -> dict:
    """Mean, standard deviation and 95 % confidence interval of the mean (Student t) over the
    seeds of one configuration, for macro-F1, macro-F1 over the present classes and each
    class's F1; one seed gives no interval (NaN).

    >>> rows = [{"test": {"macro_f1": m, "macro_f1_present": m, "f1": [m], "images": 4}, "minutes": 1.0,
    ...          "settled": True, "epochs_run": 10} for m in (0.6, 0.7, 0.8)]
    >>> s = summarise(rows)["macro_f1"]
    >>> round(s["mean"], 3), round(s["ci95"], 3)
    (0.7, 0.248)
    """
    from phenoskel.sorghum.ab_metrics import mean_confidence_interval  # the Student-t interval of Fig. 3.14

    def stat(values: list[float]) -> dict:
        mean, _, high, n = mean_confidence_interval(values)
        sd = float(np.std(values, ddof=1)) if n > 1 else float("nan")
        return {"mean": mean, "sd": sd, "ci95": high - mean, "n": n, "values": [float(v) for v in values]}

    classes = len(rows[0]["test"]["f1"])
    return {
        "macro_f1": stat([r["test"]["macro_f1"] for r in rows]),
        "macro_f1_present": stat([r["test"]["macro_f1_present"] for r in rows]),
        "f1": [stat([r["test"]["f1"][c] for r in rows]) for c in range(classes)],
        "test_images": rows[0]["test"].get("images"),
        "seeds": [r.get("seed") for r in rows],
        "minutes": [r["minutes"] for r in rows],
        "settled": [r["settled"] for r in rows],
        "epochs_run": [r["epochs_run"] for r in rows],
    }


def _write_study(stem: Path, studies: list[list[dict]], *, title: str, references: tuple[str, ...], line: bool = False) -> None:
    """One JSON (every run, each configuration's summary over seeds, and its Welch tests against
    each of the ``references`` configurations), a per-class table and a per-seed table (Markdown)
    and a figure of the means with their 95 % intervals and the seeds as points; configurations
    without a finished run are left out."""
    studies = [rows for rows in studies if rows]
    if not studies:
        print(f"{stem.name}: no finished run, nothing written")
        return
    summary = [{"name": rows[0]["name"], **summarise(rows)} for rows in studies]
    by_name = {rows[0]["name"]: rows for rows in studies}
    tests = [{"name": name, "reference": reference, **versus_reference(rows, by_name[reference])}
             for reference in references if reference in by_name
             for name, rows in by_name.items() if name != reference]
    for reference in (r for r in references if r not in by_name):
        print(f"{stem.name}: no finished {reference} run, so no test against it")
    write_json(stem.with_suffix(".json"), {"title": title, "summary": summary, "versus_reference": tests,
                                           "runs": [r for rows in studies for r in rows]})
    header = "| run | seeds | " + " | ".join(CLASS_NAMES) + " | macro | macro (present) | epochs | settled | minutes |"
    lines = [header, "|" + " --- |" * (header.count("|") - 1)]
    for s in summary:
        cells = [f"{c['mean']:.3f} +- {c['ci95']:.3f}" for c in s["f1"]]
        lines.append(f"| {s['name']} | {s['macro_f1']['n']} | " + " | ".join(cells)
                     + f" | {s['macro_f1']['mean']:.3f} +- {s['macro_f1']['ci95']:.3f}"
                     + f" | {s['macro_f1_present']['mean']:.3f} +- {s['macro_f1_present']['ci95']:.3f}"
                     + f" | {'/'.join(map(str, s['epochs_run']))} | {sum(map(bool, s['settled']))} of {len(s['settled'])}"
                     + f" | {'/'.join(f'{m:.0f}' for m in s['minutes'])} |")
    text = (f"{title}; test split, {summary[0]['test_images']} images; mean +- 95 % CI over seeds\n\n" + "\n".join(lines)
            + _tests_table(tests) + "\n\nTest macro-F1 / cane F1 per seed:\n\n" + _seeds_table(summary)
            + "\n\nEvery run:\n\n" + _runs_table([r for rows in studies for r in rows]) + "\n")
    stem.with_suffix(".md").write_text(text)
    print(text)
    _interval_chart(summary, stem.with_suffix(".png"), title=title, line=line)


def versus_reference(rows: list[dict], reference: list[dict]) -> dict:
    """Differences of the mean macro-F1 and cane F1 from the reference configuration's, each with
    the two-sided p of Welch's t-test over seeds (NaN with fewer than 2 seeds on either side, or
    when neither side varies).

    >>> def runs(*macro):
    ...     return [{"test": {"macro_f1": m, "f1": [1.0, m]}} for m in macro]
    >>> t = versus_reference(runs(0.90, 0.91, 0.92), runs(0.80, 0.81, 0.82))
    >>> round(t["macro_f1"]["difference"], 3), t["macro_f1"]["p"] < 0.001
    (0.1, True)
    """
    from scipy import stats

    def test(pick) -> dict:
        a, b = [pick(r) for r in rows], [pick(r) for r in reference]
        p = float(stats.ttest_ind(a, b, equal_var=False).pvalue) if min(len(a), len(b)) > 1 else float("nan")
        return {"difference": float(np.mean(a) - np.mean(b)), "p": p, "n": [len(a), len(b)]}

    return {"macro_f1": test(lambda r: r["test"]["macro_f1"]), "cane_f1": test(lambda r: r["test"]["f1"][CANE])}


def _tests_table(tests: list[dict]) -> str:
    """The Welch tests of a study as Markdown, one table per reference ("" without one)."""
    text = ""
    for reference in dict.fromkeys(t["reference"] for t in tests):
        lines = [f"\n\nAgainst {reference} (Welch's t-test over seeds, two-sided p):\n",
                 "| run | seeds | macro-F1 difference | p | cane F1 difference | p |", "| --- | --- | --- | --- | --- | --- |"]
        for t in (t for t in tests if t["reference"] == reference):
            m, c = t["macro_f1"], t["cane_f1"]
            lines.append(f"| {t['name']} | {m['n'][0]} vs {m['n'][1]} | {m['difference']:+.3f} | {m['p']:.2g} "
                         f"| {c['difference']:+.3f} | {c['p']:.2g} |")
        text += "\n".join(lines)
    return text


def _seeds_table(summary: list[dict]) -> str:
    """Each configuration's test macro-F1 / cane F1 seed by seed, then their means +- 95 % interval."""
    def interval(stat: dict) -> str:
        return f"{stat['mean']:.3f}" + ("" if stat["n"] < 2 else f" +- {stat['ci95']:.3f}")

    seeds = sorted({seed for s in summary for seed in s["seeds"]})
    header = "| run | " + " | ".join(f"seed {seed}" for seed in seeds) + " | macro-F1 | cane F1 |"
    lines = [header, "|" + " --- |" * (header.count("|") - 1)]
    for s in summary:
        by_seed = {seed: f"{m:.3f} / {c:.3f}" for seed, m, c in zip(s["seeds"], s["macro_f1"]["values"], s["f1"][CANE]["values"])}
        pairs = [by_seed.get(seed, "—") for seed in seeds]
        lines.append(f"| {s['name']} | " + " | ".join(pairs) + f" | {interval(s['macro_f1'])} | {interval(s['f1'][CANE])} |")
    return "\n".join(lines)


def _runs_table(runs: list[dict]) -> str:
    """Per-class test F1 of every run, with where it ran and its wall and CPU minutes."""
    header = "| run | seed | " + " | ".join(CLASS_NAMES) + " | macro | macro (present) | best epoch | epochs | minutes (wall / CPU) | device |"
    lines = [header, "|" + " --- |" * (header.count("|") - 1)]
    for r in runs:
        cpu = f"{r['cpu_minutes']:.1f}" if r.get("cpu_minutes") is not None else "?"
        # some epochs (how many, when known) whose time is not in the minutes
        untimed = r.get("untimed_epochs", 0)
        wall = f"{r['minutes']:.1f}" + ("" if untimed == 0 else f" (+{untimed or '?'} epochs untimed)")
        lines.append(f"| {r['name']} | {r['seed']} | " + " | ".join(f"{f:.3f}" for f in r["test"]["f1"])
                     + f" | {r['test']['macro_f1']:.3f} | {r['test']['macro_f1_present']:.3f} | {r['best_epoch']}"
                     + f" | {r['epochs_run']} | {wall} / {cpu} | {r.get('device', '?')} |")
    return "\n".join(lines)


def _interval_chart(summary: list[dict], path: Path, *, title: str, line: bool = False) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["name"] for s in summary]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(names)), 3.5))
    for offset, key, label in ((-0.15, "macro_f1_present", "macro-F1 (present classes)"), (0.15, None, "cane F1")):
        stats = [s[key] if key else s["f1"][CANE] for s in summary]
        means = [st["mean"] for st in stats]
        errors = [0.0 if np.isnan(st["ci95"]) else st["ci95"] for st in stats]
        xs = x + (0 if line else offset)
        ax.errorbar(xs, means, yerr=errors, fmt="-o" if line else "o", capsize=4, label=label)
        for xi, st in zip(xs, stats):
            ax.plot([xi] * len(st["values"]), st["values"], ".", color="grey", alpha=0.6)
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("F1 on test images")
    ax.set_title(title, fontsize=8)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    make = sub.add_parser("make-data", help="render a labelled set of generated vines")
    make.add_argument("--out", type=Path, default=Path("data/generated/seg_vines"))
    make.add_argument("--vines", type=int, default=36)
    make.add_argument("--positions", type=int, default=3, help="slider stops per vine (2 pairs each)")
    make.add_argument("--seed", type=int, default=1000)
    make.add_argument("--scale", type=int, default=1, help="image size factor: 1 = 612x512, 2 = 1224x1024, 4 = 2448x2048")
    make.add_argument("--vine-seeds", type=int, nargs="+", default=None, help="render only these vines (e.g. the test split's), same lighting as in the full set")
    go = sub.add_parser("run", help="train and evaluate; writes Fig. 4.5, 4.7, the data-size curve, 4.8 and Table 4.1")
    go.add_argument("--data", type=Path, default=Path("data/generated/seg_vines"))
    go.add_argument("--out", type=Path, default=Path("results/seg"))
    go.add_argument("--epochs", type=int, default=150, help="epochs of a run, the same for all (with --patience a run may stop earlier)")
    go.add_argument("--crops-per-epoch", type=int, default=TrainConfig.crops_per_epoch)
    go.add_argument("--augment-crops-per-epoch", type=int, default=None, help="crops per epoch of the ablation runs (default: --crops-per-epoch)")
    go.add_argument("--final-run", type=Path, default=None, help="finished default-config run folder: Table 4.1 and Fig. 4.8 use it")
    go.add_argument("--val-every", type=int, default=5, help="validate every N epochs (and after the last)")
    go.add_argument("--patience", type=int, default=0, help="stop a run after this many validations in a row without a new best; 0 = the whole schedule")
    go.add_argument("--train-images", default="64", help="training images per run, spread over the train split's vines (Sec. 4.3.1: 64), or 'all'")
    go.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="one run per seed of each configuration")
    go.add_argument("--sizes", nargs="+", default=["16", "32", "64", "all"], help="training images of the data-size curve")
    go.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    go.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 avoids oversubscription on shared cores)")
    go.add_argument("--parts", default="models,augment,sizes,dilation", help="comma list of models, augment, sizes, dilation")
    go.add_argument("--augmentations", nargs="+", choices=list(ABLATIONS), default=list(ABLATIONS),
                    help="the Fig. 4.7 runs to train or report (default: all); the UNet of Fig. 4.5 is trained too")
    go.add_argument("--report-only", action="store_true", help="train nothing: write the studies from the --records alone")
    go.add_argument("--records", type=Path, default=None, help="folder of finished-run records (kept in git: experiments/records/seg_converged); recorded runs are not trained again")
    args = parser.parse_args()
    if args.command == "make-data":
        make_data(args.out, vines=args.vines, positions=args.positions, seed=args.seed, scale=args.scale, vine_seeds=args.vine_seeds)
    else:
        import torch

        torch.set_num_threads(args.threads)
        def images(value: str) -> int | None:
            return None if value == "all" else int(value)

        run(args.data, args.out, epochs=args.epochs, crops_per_epoch=args.crops_per_epoch,
            augment_crops_per_epoch=args.augment_crops_per_epoch or args.crops_per_epoch, final_run=args.final_run,
            parts=set(args.parts.split(",")), val_every=args.val_every, seeds=tuple(args.seeds),
            train_images=images(args.train_images), patience=args.patience or None,
            sizes=tuple(images(v) for v in args.sizes), device=args.device, records=args.records,
            report_only=args.report_only, augmentations=tuple(args.augmentations))

if __name__ == "__main__":
    main()
