"""The typer application and its subcommands."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, TextIO

import typer
from rich.console import Console
from rich.markup import escape

from swarmguard import __version__
from swarmguard.behaviours import BEHAVIOURS
from swarmguard.bridge import (
    FLAGS_CHANNEL,
    TRUST_CHANNEL,
    BroadcastLayout,
    ObeyedFlagsWarning,
    UnmeasuredDefenceWarning,
)
from swarmguard.bridge.bus import LAB_URL
from swarmguard.checks import check_probability
from swarmguard.cli.animate import animate_run, record_run
from swarmguard.cli.bridge import WatchOptions, describe_run, import_lcm, run_lab_sim, watch
from swarmguard.cli.demo import run_demo
from swarmguard.cli.detect import (
    calibrate_with_progress,
    evaluate_with_progress,
    parse_positive_numbers,
    parse_runs,
    parse_size_bands,
    run_experiment_with_progress,
)
from swarmguard.cli.identify import identify_with_report
from swarmguard.cli.messages import CommandFlag, command_flags, command_line_message
from swarmguard.cli.progress import progress_bar
from swarmguard.cli.reference import import_with_progress, replay_with_report
from swarmguard.cli.shipped import shipped_detector_table
from swarmguard.cli.simulate import simulate_datasets
from swarmguard.cli.train import train_with_progress
from swarmguard.detection.envelope import OutsideEnvelopeWarning
from swarmguard.errors import ConfigurationError, InputError, SwarmguardError
from swarmguard.experiments import (
    EXPERIMENT_TRAIN_RUNS,
    EXPERIMENT_TUNING_RUNS,
    LAB_CAUTIOUS_LIGHTER_PENALTY,
    LAB_LIGHTER_PENALTY,
    LAB_TRAIN_RUNS,
    LAB_TRUST_DEFENCE,
    LAB_TUNING_RUNS,
    NESTED_CAUTIOUS_PENALTIES,
    NESTED_PENALTIES,
    REDTEAM_MARGINS,
    TRUST_DEFENCE,
    Trust,
    countermeasure_lines,
    redteam_lines,
    run_countermeasure_experiment,
    run_lab_experiment,
    run_paper_experiment,
    run_redteam_experiment,
)
from swarmguard.pretrained import detector_path
from swarmguard.scaleout import executor_for
from swarmguard.simulation.generate import PAPER_TRAIN_RUNS, PAPER_TUNING_RUNS
from swarmguard.simulation.presets import load_preset, override_preset
from swarmguard.training import TrainingConfig, train_residual_model
from swarmguard.training.ablation import ABLATIONS, run_ablation
from swarmguard.training.search import TrainingPlan, load_training_plan, run_search

__all__ = ["app", "main"]

app = typer.Typer(
    name="swarmguard",
    help="Find antagonists in robot swarms that deploy with Lloyd's algorithm.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()
error_console = Console(stderr=True)


#: Per command: library keyword -> the command's parameter that feeds it, where the names differ.
KEYWORD_ALIASES: dict[str, dict[str, str]] = {
    "demo": {"behaviour": "antagonist"},
    "simulate": {"behaviour": "antagonists"},
    "train": {"learning_rate": "lr"},
    "ablation": {"learning_rate": "lr"},
    "search": {"validation": "validation_data"},
    "calibrate": {"tuning": "data", "detector": "model", "criterion_name": "criterion"},
    "watch": {"duration_s": "duration", "url": "lcm", "trust": "trust_weight"},
    "lab-sim": {
        "behaviour": "antagonist",
        "flags_timeout_s": "flags_timeout",
        "start_delay_s": "start_delay",
        "url": "lcm",
    },
}


@contextmanager
def _exit_on_error(command: str) -> Iterator[None]:
    """Report a :class:`SwarmguardError` in red on standard error, naming ``command``'s flags
    where it names keyword arguments (:data:`KEYWORD_ALIASES`), and exit with status 2; show
    each :class:`OutsideEnvelopeWarning` as a yellow ``warning:`` line (the first
    :data:`ENVELOPE_WARNINGS_SHOWN` of them, then how many more there were)."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", OutsideEnvelopeWarning)
        printer = _WarningLines(warnings.showwarning)
        warnings.showwarning = printer.show
        try:
            yield
        except SwarmguardError as error:
            message = command_line_message(error, command_line_flags(command))
            error_console.print(f"[red]error:[/red] {escape(message)}", soft_wrap=True)
            raise typer.Exit(code=2) from error
        finally:
            printer.print_unshown()


#: Envelope warnings a command prints in full; an experiment that simulates thousands of
#: swarms outside a detector's envelope says how many more there were instead.
ENVELOPE_WARNINGS_SHOWN = 5


class _WarningLines:
    """A ``warnings.showwarning`` that prints envelope warnings as ``warning:`` lines, the
    first :data:`ENVELOPE_WARNINGS_SHOWN` in full, and the watcher's inferred countermeasure
    and unmeasured defence too, and passes every other warning to ``shown``."""

    def __init__(self, shown: Callable[..., None]) -> None:
        self.shown, self.count = shown, 0

    def show(
        self,
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        if issubclass(category, ObeyedFlagsWarning | UnmeasuredDefenceWarning):
            error_console.print(f"[yellow]warning:[/yellow] {escape(str(message))}", soft_wrap=True)
            return
        if not issubclass(category, OutsideEnvelopeWarning):
            self.shown(message, category, filename, lineno, file, line)
            return
        self.count += 1
        if self.count <= ENVELOPE_WARNINGS_SHOWN:
            text = escape(str(message))
            error_console.print(f"[yellow]warning:[/yellow] {text}", soft_wrap=True)

    def print_unshown(self) -> None:
        """Say how many envelope warnings were not printed, if any."""
        unshown = self.count - ENVELOPE_WARNINGS_SHOWN
        if unshown > 0:
            error_console.print(
                f"[yellow]warning:[/yellow] {unshown:,} more like these (outside the detector's "
                "envelope), not shown",
                soft_wrap=True,
            )


@functools.cache
def command_line_flags(command: str) -> dict[str, CommandFlag]:
    """The flags of ``command`` (``"train"``) by the library keyword each sets."""
    parameters = typer.main.get_command(app).commands[command]
    return command_flags(parameters, KEYWORD_ALIASES.get(command))


#: Where parallel work runs (simulate, search, ablation).
_Backend = Annotated[
    str, typer.Option(help="local (processes here) or ray (a Ray cluster, --address).")
]
_Address = Annotated[
    str | None,
    typer.Option(help="With --backend ray: the cluster's HOST:PORT (default: Ray on 127.0.0.1)."),
]


def _version(show: bool) -> None:
    if show:
        console.print(f"swarmguard {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """Find antagonists in robot swarms that deploy with Lloyd's algorithm."""


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Folder for the figure and the report.")] = Path(
        "swarmguard-demo"
    ),
    antagonist: Annotated[
        str, typer.Option(help=f"Antagonist behaviour: {', '.join(sorted(BEHAVIOURS))}.")
    ] = "spoofing",
    robots: Annotated[
        int | None,
        typer.Option(
            min=2, max=200, help="Robots in the swarm (default: as the sim preset draws)."
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            help="The scenario's seed; default: the first scene of the countermeasure experiment "
            "in which the antagonist won its ROI without the countermeasure and lost it with it."
        ),
    ] = None,
    detector: Annotated[
        str | None,
        typer.Option(
            help="A shipped detector's name (swarmguard detectors) or a detector file; "
            "default: default."
        ),
    ] = None,
) -> None:
    """Simulate a swarm with one antagonist without and with the detector in the loop excluding
    what it flags, and write a figure, an animation and a short report."""
    with _exit_on_error("demo"):
        figure, report, animation = run_demo(out, antagonist, robots, seed, detector)
    typer.echo(f"figure: {figure}")
    typer.echo(f"animation: {animation}")
    typer.echo(f"report: {report}")


@app.command("animate")
def animate_command(
    data: Annotated[Path, typer.Argument(help="A dataset folder (simulated, imported or lab).")],
    run: Annotated[int, typer.Option(help="The run id to animate.")],
    out: Annotated[
        Path | None, typer.Option(help="The animation to write: .gif, or .mp4 (ffmpeg).")
    ] = None,
    rerun: Annotated[
        Path | None,
        typer.Option(help="Also (or instead) record the run for Rerun's viewer: an .rrd file."),
    ] = None,
    detector: Annotated[
        str | None,
        typer.Option(help="Draw this detector's view: a shipped name or a detector file."),
    ] = None,
) -> None:
    """Animate one run step by step: cells, trajectories, ROIs and, with --detector, each
    robot's p-value and flags; --rerun records it for Rerun's viewer (the view extra)."""
    with _exit_on_error("animate"):
        if out is None and rerun is None:
            raise InputError("animate: give --out FILE.gif (or .mp4), --rerun FILE.rrd, or both")
        if out is not None:
            typer.echo(f"animation: {animate_run(data, run, out, detector)}")
        if rerun is not None:
            typer.echo(f"recording: {record_run(data, run, rerun, detector)}")


@app.command("view")
def view_command(
    recordings: Annotated[list[Path], typer.Argument(help="Rerun recordings (.rrd) to show.")],
    web: Annotated[
        bool | None,
        typer.Option(
            "--web/--native",
            help="The web viewer on 127.0.0.1, or the native one (default: native where there "
            "is a display).",
        ),
    ] = None,
) -> None:
    """Open recordings of --rerun in Rerun's viewer, with its usage analytics off (the view
    extra)."""
    from swarmguard.viz.rerun_view import launch_viewer

    with _exit_on_error("view"):
        viewer = launch_viewer(recordings, web=web)
    typer.echo(f"viewer: {viewer.where}; close it, or kill that pid)")


@app.command()
def simulate(
    out: Annotated[Path, typer.Option(help="Dataset folder (with --paper: a folder of them).")],
    runs: Annotated[
        int | None, typer.Option(min=1, help="Number of runs (not with --paper).")
    ] = None,
    antagonists: Annotated[
        str,
        typer.Option(
            help="Comma-separated antagonist types each antagonist is drawn from, or 'none' for "
            f"normal runs: {', '.join(sorted(BEHAVIOURS))}."
        ),
    ] = "none",
    per_run: Annotated[int, typer.Option(min=1, help="Antagonists per run.")] = 1,
    preset: Annotated[
        str,
        typer.Option(
            help="sim, hardware, hera-lab, hera-lab-cautious, realistic, or a .toml/.yaml "
            "preset file."
        ),
    ] = "sim",
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random choice.")] = 0,
    workers: Annotated[
        int | None, typer.Option(min=1, help="Worker processes (default: all cores).")
    ] = None,
    paper: Annotated[
        bool, typer.Option("--paper", help="Write the paper's whole data protocol (SPEC §7).")
    ] = False,
    scale: Annotated[
        float, typer.Option(min=0.0, help="With --paper: multiply every count by this.")
    ] = 1.0,
    train_runs: Annotated[
        int, typer.Option(min=1, help="With --paper: runs to train on (the paper: 350).")
    ] = PAPER_TRAIN_RUNS,
    tuning_runs: Annotated[
        int, typer.Option(min=1, help="With --paper: runs to calibrate on (the paper: 100).")
    ] = PAPER_TUNING_RUNS,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a different dataset in OUT.")
    ] = False,
    settings: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Override a preset field, KEY=VALUE in TOML syntax (repeatable): "
            "--set robots=[3,5] --set realism.broadcast_noise_std=0.004.",
        ),
    ] = None,
    backend: _Backend = "local",
    address: _Address = None,
) -> None:
    """Simulate seeded runs into Parquet datasets; rerun the same command to resume."""
    with _exit_on_error("simulate"):
        if paper == (runs is not None):
            raise ConfigurationError("give either --runs N or --paper")
        kinds = (
            ()
            if antagonists.strip() == "none"
            else tuple(kind.strip() for kind in antagonists.split(",") if kind.strip())
        )
        folders = simulate_datasets(
            out,
            override_preset(load_preset(preset), settings or []),
            seed,
            workers,
            overwrite,
            runs=runs,
            antagonists=kinds,
            per_run=per_run,
            paper=paper,
            scale=scale,
            train_runs=train_runs,
            tuning_runs=tuning_runs,
            backend=backend,
            address=address,
        )
    for folder in folders:
        typer.echo(f"dataset: {folder}")


@app.command("import-reference")
def import_reference_command(
    src: Annotated[
        Path, typer.Argument(help="A clone of the published repository, or part of it.")
    ],
    out: Annotated[Path, typer.Argument(help="Folder for the datasets (one per source folder).")],
) -> None:
    """Convert the published AntagonisticAgents runs into swarmguard datasets, safely."""
    with _exit_on_error("import-reference"):
        report = import_with_progress(src, out)
    for name, folder in report.datasets.items():
        typer.echo(f"dataset: {folder} ({report.runs[name]} runs)")
    for path, reason in report.errors.items():
        error_console.print(f"[red]error:[/red] {escape(f'{path}: {reason}')}", soft_wrap=True)
    if report.errors:
        error_console.print(f"{len(report.errors)} file(s) could not be imported")
        raise typer.Exit(code=1)


@app.command()
def replay(
    dataset: Annotated[Path, typer.Argument(help="An imported dataset (import-reference).")],
    figure: Annotated[
        Path | None, typer.Option(help="Figure of the worst run (default: DATASET/replay.png).")
    ] = None,
) -> None:
    """Re-simulate imported published runs and print how far ours deviate from theirs."""
    with _exit_on_error("replay"):
        replay_with_report(dataset, figure or dataset / "replay.png", console)
    typer.echo(f"figure: {figure or dataset / 'replay.png'}")


@app.command("identify")
def identify_command(
    data: Annotated[
        Path, typer.Option(help="Real runs: a dataset from import-reference (their normal robots).")
    ],
    out: Annotated[Path, typer.Option(help="The preset file (.toml) to write.")],
    base: Annotated[
        str, typer.Option(help="Preset whose scenes and loop settings simulate the runs.")
    ] = "hardware",
    holdout: Annotated[
        float,
        typer.Option(
            min=0.0, max=0.95, help="Fraction of the runs held out of the fit and reported on."
        ),
    ] = 0.5,
    trials: Annotated[int, typer.Option(min=1, help="Candidates the optimiser tries.")] = 300,
    replicates: Annotated[
        int, typer.Option(min=1, help="Simulated copies of each fitted run per candidate.")
    ] = 4,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the split and the search.")] = 0,
    lighter_penalty: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="Weight of the mismatches where the simulation is lighter than the real runs "
            "(> 1 errs towards a noisier simulation).",
        ),
    ] = 1.0,
) -> None:
    """Fit the simulator's motion perturbations to real runs and write them as a preset."""
    with _exit_on_error("identify"):
        result = identify_with_report(
            data,
            out,
            base,
            holdout,
            trials,
            replicates,
            seed,
            lighter_penalty,
            console,
            [
                "swarmguard",
                "identify",
                "--data",
                str(data),
                "--out",
                str(out),
                "--base",
                base,
                "--holdout",
                f"{holdout:g}",
                "--trials",
                str(trials),
                "--replicates",
                str(replicates),
                "--seed",
                str(seed),
                *([] if lighter_penalty == 1.0 else ["--lighter-penalty", f"{lighter_penalty:g}"]),
            ],
        )
    typer.echo(f"preset: {out} (fitted on {result.fit_runs.size} runs)")


@app.command("train")
def train_command(
    data: Annotated[
        list[Path],
        typer.Option(
            help="A dataset of normal runs (swarmguard simulate); repeatable, to learn from "
            "several."
        ),
    ],
    out: Annotated[Path, typer.Option(help="The model file to write.")],
    model: Annotated[
        str | None,
        typer.Option(
            help="paper, baseline, set or lloyd (or the --config's); or residual: the density "
            "of the one-step residual (docs/lab.md), fitted in seconds."
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            help="A training config (a search's best.toml): model, hyper-parameters and "
            "training settings; the options below override it."
        ),
    ] = None,
    epochs: Annotated[int | None, typer.Option(min=1, help="Most passes over the data.")] = None,
    batch_size: Annotated[int | None, typer.Option(min=1, help="Samples per step.")] = None,
    lr: Annotated[float | None, typer.Option(min=0.0, help="Adam's learning rate.")] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="Seed of every random choice.")] = None,
    patience: Annotated[
        int | None, typer.Option(min=1, help="Epochs without improvement before stopping.")
    ] = None,
    max_minutes: Annotated[
        float | None,
        typer.Option(
            min=0.0,
            help="Stop after this much training time; the cosine anneals by it if it comes first.",
        ),
    ] = None,
    schedule: Annotated[
        str | None,
        typer.Option(
            help="Learning rate: cosine (over --epochs, or --max-minutes if sooner) or constant."
        ),
    ] = None,
    init_from: Annotated[
        str | None,
        typer.Option(
            help="Start from this model file's or detector's model (a shipped detector's "
            "name, say) instead of fresh weights: same model and hyper-parameters."
        ),
    ] = None,
) -> None:
    """Train a model of normal motion; rerun the same command to resume after an interrupt.
    Without --config the settings default to 200 epochs, batch 512, learning rate 0.009,
    patience 20, cosine schedule, seed 0."""
    if model == "residual":
        with _exit_on_error("train"):
            given = {
                "--config": config,
                "--patience": patience,
                "--max-minutes": max_minutes,
                "--schedule": schedule,
                "--init-from": init_from,
            }
            unused = [flag for flag, value in given.items() if value is not None]
            if unused:
                raise ConfigurationError(
                    f"{', '.join(unused)}: the residual model trains for --epochs with a "
                    "cosine schedule and keeps its best epoch; leave them out"
                )
            fit = train_residual_model(
                data,
                out,
                epochs=epochs or 40,
                batch_size=batch_size or 1024,
                learning_rate=lr or 3e-3,
                seed=seed or 0,
            )
        typer.echo(f"model: {out}")
        typer.echo(
            f"best epoch {fit.best_epoch}: validation log-likelihood "
            f"{fit.validation_loglik:.3f} (one-step residual, m^-2), "
            f"{fit.train_robot_steps} robot-steps"
        )
        return
    with _exit_on_error("train"):
        plan = (
            load_training_plan(config)
            if config is not None
            else TrainingPlan(model or "", {}, TrainingConfig())
        )
        if model is not None and config is not None and model != plan.model:
            raise ConfigurationError(f"--model {model}: the config {config} trains {plan.model}")
        if not plan.model:
            raise ConfigurationError("train: give --model NAME or --config FILE")
        overrides = {
            "epochs": epochs,
            "batch_size": batch_size,
            "learning_rate": lr,
            "seed": seed,
            "patience": patience,
            "max_minutes": max_minutes,
            "schedule": schedule,
        }
        settings = dataclasses.replace(
            plan.training, **{k: v for k, v in overrides.items() if v is not None}
        )
        result = train_with_progress(
            data,
            plan.model,
            out,
            settings,
            plan.hyperparameters,
            init_from=None if init_from is None else detector_path(init_from),
        )
    typer.echo(f"model: {result.model_path}")
    typer.echo(
        f"best epoch {result.best_epoch}: validation log-likelihood "
        f"{result.best_validation_loglik:.3f} (2-D action, m^-2), {result.weights} weights"
    )
    score = result.best_validation_score
    if math.isfinite(score) and not math.isclose(score, result.best_validation_loglik):
        typer.echo(
            f"validation score, what detection thresholds: {score:.3f} "
            "(the model's own space: the paper model's 3-D encoding, as the paper reports)"
        )


@app.command("ablation")
def ablation_command(
    data: Annotated[Path, typer.Option(help="A dataset of normal runs to train on.")],
    out: Annotated[Path, typer.Option(help="The ablation's folder: networks, report.")],
    ablations: Annotated[
        str, typer.Option(help=f"Comma-separated, from {', '.join(ABLATIONS)}.")
    ] = ",".join(ABLATIONS),
    networks: Annotated[int, typer.Option(min=1, help="Networks per arm, each its own seed.")] = 10,
    epochs: Annotated[int, typer.Option(min=1, help="Epochs per network.")] = 20,
    batch_size: Annotated[int, typer.Option(min=1, help="Samples per step.")] = 512,
    lr: Annotated[float, typer.Option(min=0.0, help="Adam's learning rate.")] = 0.005,
    seed: Annotated[int, typer.Option(min=0, help="The first network's seed.")] = 0,
    backend: _Backend = "local",
    address: _Address = None,
) -> None:
    """Train N networks per arm of each ablation and compare the arms (Brunner–Munzel); rerun
    the same command to resume."""
    with _exit_on_error("ablation"):
        names = [name.strip() for name in ablations.split(",") if name.strip()]
        config = TrainingConfig(epochs, batch_size, lr, seed, patience=epochs)
        with executor_for(backend, address, 1) as pool, progress_bar() as progress:
            task = progress.add_task("networks", total=2 * networks * len(names))
            results = run_ablation(
                data,
                out,
                ablations=names,
                networks=networks,
                config=config,
                on_network=lambda name, done: progress.advance(task, done),
                pool=pool,
            )
    for result in results:
        typer.echo(f"{result.ablation.name}: p = {result.p_value:.3g}")
    typer.echo(f"report: {out / 'ablation.md'}")


@app.command("search")
def search_command(
    data: Annotated[Path, typer.Option(help="A dataset of normal runs to train on.")],
    model: Annotated[str, typer.Option(help="paper, baseline, set or lloyd.")],
    study: Annotated[Path, typer.Option(help="The study's folder: journal, models, report.")],
    trials: Annotated[int, typer.Option(min=1, help="Finished trials the study should hold.")],
    workers: Annotated[int, typer.Option(min=1, help="Trials run at once (processes).")] = 1,
    pruner: Annotated[str, typer.Option(help="median, hyperband or none.")] = "median",
    storage: Annotated[
        str | None,
        typer.Option(help="An Optuna storage URL (a database, for a cluster) instead of DIR."),
    ] = None,
    max_epochs: Annotated[int, typer.Option(min=1, help="The most epochs a trial draws.")] = 60,
    max_minutes: Annotated[
        float | None,
        typer.Option(min=0.0, help="Each trial's training time limit (its cosine anneals by it)."),
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the sampler and the trials.")] = 0,
    objective: Annotated[
        str,
        typer.Option(
            help="loglik (validation log-likelihood) or auroc (against --validation-data)."
        ),
    ] = "loglik",
    validation_data: Annotated[
        Path | None,
        typer.Option(help="auroc: simulated runs with antagonists to judge each trial on."),
    ] = None,
    backend: _Backend = "local",
    address: _Address = None,
) -> None:
    """Search a model's hyper-parameters with Optuna; rerun to resume or add trials."""
    with _exit_on_error("search"):
        found = run_search(
            data,
            model,
            study,
            trials,
            seed=seed,
            pruner=pruner,
            workers=workers,
            storage=storage,
            max_epochs=max_epochs,
            max_minutes=max_minutes,
            backend=backend,
            address=address,
            objective=objective,
            validation=validation_data,
        )
    typer.echo(f"{found.trials} trials ({found.pruned} pruned); best {found.best_value:.3f}")
    typer.echo(f"config: {found.config}")
    typer.echo(f"report: {found.report}")


def _probability_or_none(name: str) -> Callable[[float | None], float | None]:
    """An option callback refusing a value of ``name`` outside (0, 1) before any work."""

    def check(value: float | None) -> float | None:
        if value is not None:
            try:
                check_probability(name, value)
            except ConfigurationError as error:
                raise typer.BadParameter(str(error)) from error
        return value

    return check


@app.command("calibrate")
def calibrate_command(
    model: Annotated[
        str,
        typer.Option(
            help="A trained model file (swarmguard train), or a detector (file or shipped name) "
            "whose model to recalibrate."
        ),
    ],
    data: Annotated[
        list[Path],
        typer.Option(
            help="Normal tuning runs: simulated, or a lab's own real runs; repeatable: each "
            "dataset is a stratum that holds the rate."
        ),
    ],
    out: Annotated[Path, typer.Option(help="The detector file to write.")],
    fpr: Annotated[
        float, typer.Option(help="False-positive rate to hold on normal robots.")
    ] = 0.05,
    criterion: Annotated[
        str,
        typer.Option(
            help="naive, binomial, mean or joint (with --model a joint detector: its references "
            "are kept and --data sets the threshold only)."
        ),
    ] = "mean",
    mode: Annotated[
        str,
        typer.Option(
            help="anytime: the rate holds for flags at any step of a run; final: for the "
            "decision at the end only."
        ),
    ] = "anytime",
    confidence: Annotated[
        float | None,
        typer.Option(
            callback=_probability_or_none("confidence"),
            help="How sure to be that the realised rate is at most --fpr (e.g. 0.9); default: "
            "the rate holds on average over tuning sets.",
        ),
    ] = None,
    runs: Annotated[
        str | None,
        typer.Option(help="Calibrate on these runs of --data only, e.g. 0-40,45 (default: all)."),
    ] = None,
    allow_training_data: Annotated[
        bool,
        typer.Option(
            help="Calibrate even on the model's training data (refused by default: the rate "
            "would not hold on new runs)."
        ),
    ] = False,
    size_bands: Annotated[
        str | None,
        typer.Option(
            help="Swarm sizes that end a stratum, e.g. 20,100: 1-20, 21-100 and more robots "
            "each hold the rate (default: one band)."
        ),
    ] = None,
    by_swarm_size: Annotated[
        bool,
        typer.Option(
            help="With --size-bands: decide each robot at its swarm's band's threshold, not at "
            "the lowest of all bands."
        ),
    ] = False,
    swarm_fdr: Annotated[
        float | None,
        typer.Option(
            callback=_probability_or_none("swarm_fdr"),
            help="Decide the robots of a swarm together, by Benjamini-Hochberg at this level "
            "(e.g. 0.1): false flags then make up at most this share of a swarm's flags on "
            "average, instead of each normal robot being flagged at most at --fpr.",
        ),
    ] = None,
) -> None:
    """Calibrate a criterion's threshold on normal tuning runs into a detector file; with
    several --data or --size-bands, the lowest threshold of the strata, so each holds the rate."""
    with _exit_on_error("calibrate"):
        detector = calibrate_with_progress(
            model,
            data,
            criterion,
            fpr,
            mode,
            out,
            confidence,
            parse_runs(runs),
            allow_training_data,
            parse_size_bands(size_bands),
            by_swarm_size,
            swarm_fdr,
        )
    calibration = detector.calibration
    sure = "" if calibration.confidence is None else f" ({calibration.confidence:.0%} sure)"
    typer.echo(f"detector: {out}")
    typer.echo(
        f"{calibration.criterion.name} criterion, {calibration.mode}, "
        f"FPR {calibration.fpr:g}{sure}: "
        f"threshold {calibration.threshold:.4g} from {calibration.tuning_scores.size} normal "
        f"robots of {detector.tuning['runs']} runs"
        + (f" (the lowest of {len(calibration.strata)} strata)" if calibration.strata else "")
    )
    for stratum in calibration.strata:
        typer.echo(f"  {stratum.name}: {stratum.robots} robots, threshold {stratum.threshold:.4g}")
    if calibration.by_swarm_size:
        typer.echo("each robot is decided at the lowest threshold of its swarm size's strata")
    if calibration.swarm_fdr is not None:
        typer.echo(
            f"the robots of a swarm are decided together: Benjamini-Hochberg at "
            f"{calibration.swarm_fdr:g} on their p-values"
        )


@app.command("evaluate")
def evaluate_command(
    detector: Annotated[
        list[str],
        typer.Option(
            help="A shipped detector's name (swarmguard detectors) or a detector file "
            "(swarmguard calibrate); repeatable."
        ),
    ],
    data: Annotated[list[Path], typer.Option(help="A test dataset folder; repeatable.")],
    out: Annotated[Path, typer.Option(help="Folder for metrics.json, report.md and figures.")],
    seed: Annotated[int, typer.Option(min=0, help="Seed of the bootstrap intervals.")] = 0,
    runs: Annotated[
        str | None,
        typer.Option(help="Measure on these runs of --data only, e.g. 41-71 (default: all)."),
    ] = None,
    swarm_fdr: Annotated[
        float | None,
        typer.Option(
            callback=_probability_or_none("swarm_fdr"),
            help="Decide as detectors that judge the robots of a swarm together, by "
            "Benjamini-Hochberg at this level (see calibrate --swarm-fdr).",
        ),
    ] = None,
) -> None:
    """Measure detectors on test runs: TPR, FPR, PPV with 95 % intervals, per-step rates, ROC."""
    with _exit_on_error("evaluate"):
        paths = evaluate_with_progress(detector, data, out, seed, parse_runs(runs), swarm_fdr)
    typer.echo(f"report: {out / 'report.md'} ({len(paths)} files)")


def _layout(channel: str, length: int, x_index: int, y_index: int) -> BroadcastLayout:
    return BroadcastLayout(channel=channel, length=length, x_index=x_index, y_index=y_index)


#: The options that say where broadcasts are and what they hold (watch, lab-sim, import-lcm).
_Channel = Annotated[str, typer.Option(help="The channel the robots broadcast on (SPEC §10).")]
_Length = Annotated[int, typer.Option(min=1, help="Values in a broadcast vector_t.")]
_XIndex = Annotated[int, typer.Option(min=0, help="Index of x (metres) in a broadcast.")]
_YIndex = Annotated[int, typer.Option(min=0, help="Index of y (metres) in a broadcast.")]


@app.command("watch")
def watch_command(
    area: Annotated[
        Path,
        typer.Option(help="The polygon: the lab's hw_config.yaml with vertices, or TOML/JSON."),
    ],
    lcm: Annotated[
        str | None,
        typer.Option(help=f"Watch live on this LCM bus (the lab: {LAB_URL})."),
    ] = None,
    log: Annotated[
        Path | None, typer.Option(help="Replay an LCM log instead, as fast as possible.")
    ] = None,
    detector: Annotated[
        str,
        typer.Option(
            help="A shipped detector's name or a detector file (default: the lab's detector of "
            "the one-step residual; hera-lab is its flow)."
        ),
    ] = "hera-lab-residual",
    out: Annotated[
        Path, typer.Option(help="Where the received run is written as a dataset when it stops.")
    ] = Path("swarmguard-watch"),
    record: Annotated[
        Path | None, typer.Option(help="Also record every broadcast to this LCM log.")
    ] = None,
    countermeasure: Annotated[
        bool, typer.Option(help="The swarm excludes the robots flagged (as lab-sim does).")
    ] = False,
    trust_weight: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="With --countermeasure, the trust defence: publish each robot's trust and the "
            "power weight it is to take, a robot of no trust ceding this many polygon areas per "
            f"robot (0: flags only; {LAB_TRUST_DEFENCE.weight:g}: the lab's defence, "
            "docs/redteam.md). The robots must weigh their cells by it, as lab-sim "
            "--trust-weight does.",
        ),
    ] = 0.0,
    trust_below: Annotated[
        float,
        typer.Option(help="Trust falls below this many times the flag level's p-value (> 1)."),
    ] = LAB_TRUST_DEFENCE.below,
    trust_fall: Annotated[
        float,
        typer.Option(help="The most a robot's trust may fall in one step, in (0, 1]."),
    ] = LAB_TRUST_DEFENCE.fall,
    trust_flag_below: Annotated[
        float,
        typer.Option(
            help="With trust, flag a robot only at or below this multiple of the flag level, "
            "in (0, 1] (in between its trust falls to none and it stays in the swarm). 0.75 was "
            "measured with hera-lab-residual; with --detector hera-lab it lets brute force "
            "through (the watcher warns): give 1, or --trust-confirm (docs/redteam.md).",
        ),
    ] = LAB_TRUST_DEFENCE.flag_below,
    trust_confirm: Annotated[
        str | None,
        typer.Option(
            help="With trust and a lower bar below 1, a second judge (a shipped name or a "
            "file): a robot between the lower bar and the flag level is flagged once it flags "
            "it too. hera-lab-residual beside --detector hera-lab is measured in "
            "docs/redteam.md.",
        ),
    ] = None,
    channel: _Channel = "/robot/euler",
    flags_channel: Annotated[str, typer.Option(help="Where decisions go.")] = FLAGS_CHANNEL,
    trust_channel: Annotated[
        str, typer.Option(help="Where trust and power weights go (with --trust-weight).")
    ] = TRUST_CHANNEL,
    length: _Length = 6,
    x_index: _XIndex = 0,
    y_index: _YIndex = 1,
    duration: Annotated[
        float | None, typer.Option(min=0.0, help="Stop after this many seconds (live).")
    ] = None,
    steps: Annotated[int | None, typer.Option(min=1, help="Stop after this many steps.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace what is in --out.")] = False,
    rerun: Annotated[
        Path | None,
        typer.Option(help="Record the map and every decision for Rerun's viewer: an .rrd file."),
    ] = None,
    view: Annotated[
        bool,
        typer.Option(
            help="Show the map and the p-values live in Rerun's viewer (native where there is "
            "a display, else a web page on 127.0.0.1); the view extra."
        ),
    ] = False,
) -> None:
    """Watch a swarm on its LCM bus (or replay a log): group the broadcasts into steps, run the
    online detector, publish its decisions, show them live, and write the run as a dataset.
    Stop with Ctrl-C."""
    with _exit_on_error("watch"):
        options = WatchOptions(
            area=area,
            out=out,
            detector=detector,
            lcm=lcm,
            log=log,
            record=record,
            countermeasure=countermeasure,
            trust=_trust(trust_weight, trust_below, trust_fall, trust_flag_below, trust_confirm),
            layout=_layout(channel, length, x_index, y_index),
            flags_channel=flags_channel,
            trust_channel=trust_channel,
            duration_s=duration,
            steps=steps,
            overwrite=overwrite,
            rerun=rerun,
            view=view,
        )
        path, _ = watch(options, console)
    typer.echo(f"dataset: {path}")


@app.command("lab-sim")
def lab_sim_command(
    lcm: Annotated[str, typer.Option(help="The LCM bus to broadcast on.")] = LAB_URL,
    preset: Annotated[str, typer.Option(help="The scenarios' preset (a name or a file).")] = (
        "hera-lab"
    ),
    antagonist: Annotated[
        str, typer.Option(help=f"One of {', '.join(sorted(BEHAVIOURS))}, or none.")
    ] = "sneaky",
    robots: Annotated[
        int | None, typer.Option(min=2, help="Robots (default: drawn by the preset).")
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the scenario.")] = 0,
    speed: Annotated[
        float, typer.Option(min=0.0, help="1: real time; 0: as fast as the watcher decides.")
    ] = 1.0,
    countermeasure: Annotated[
        bool, typer.Option(help="The robots exclude the ones the flags name.")
    ] = False,
    trust_weight: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="With --countermeasure, the trust defence: the robots also weigh their cells "
            "by the power weights watch --trust-weight publishes; give the same weight "
            "(0: flags only).",
        ),
    ] = 0.0,
    flags_timeout: Annotated[
        float, typer.Option(min=0.0, help="Seconds to wait for a step's flags.")
    ] = 2.0,
    channel: _Channel = "/robot/euler",
    flags_channel: Annotated[str, typer.Option(help="Where the flags come from.")] = (
        FLAGS_CHANNEL
    ),
    trust_channel: Annotated[
        str, typer.Option(help="Where the trust comes from (with --trust-weight).")
    ] = TRUST_CHANNEL,
    length: _Length = 6,
    x_index: _XIndex = 0,
    y_index: _YIndex = 1,
    area_out: Annotated[
        Path | None, typer.Option(help="Write the run's area file here, for watch --area.")
    ] = None,
    start_delay: Annotated[
        float, typer.Option(min=0.0, help="Seconds to wait after writing it, for watch to start.")
    ] = 0.0,
) -> None:
    """A simulated lab: simulated robots broadcast on the bus as the lab's do and, with
    --countermeasure, exclude the robots that swarmguard watch flags (with --trust-weight, also
    weigh their cells by the trust it publishes)."""
    with _exit_on_error("lab-sim"):
        run = run_lab_sim(
            lcm,
            preset,
            antagonist,
            robots,
            seed,
            speed=speed,
            countermeasure=countermeasure,
            flags_timeout_s=flags_timeout,
            layout=_layout(channel, length, x_index, y_index),
            flags_channel=flags_channel,
            trust_weight=trust_weight,
            trust_channel=trust_channel,
            area_out=area_out,
            start_delay_s=start_delay,
        )
    for line in describe_run(run):
        typer.echo(line)


@app.command("import-lcm")
def import_lcm_command(
    log: Annotated[Path, typer.Argument(help="An LCM log (lcm-logger's or watch --record's).")],
    area: Annotated[Path, typer.Option(help="The polygon file (as for watch).")],
    out: Annotated[Path, typer.Option(help="The dataset folder to write.")],
    channel: _Channel = "/robot/euler",
    length: _Length = 6,
    x_index: _XIndex = 0,
    y_index: _YIndex = 1,
    overwrite: Annotated[bool, typer.Option(help="Replace what is in --out.")] = False,
) -> None:
    """Turn an LCM log of the robots' broadcasts into a swarmguard dataset."""
    with _exit_on_error("import-lcm"):
        path, watcher = import_lcm(
            log, area, out, _layout(channel, length, x_index, y_index), overwrite
        )
    typer.echo(f"{len(watcher.boundaries)} steps; faults: {dict(watcher.faults)}")
    typer.echo(f"dataset: {path}")


@app.command("detectors")
def detectors_command() -> None:
    """List the detectors that ship with swarmguard and how each was made."""
    with _exit_on_error("detectors"):
        table = shipped_detector_table()
    console.print(table)


@app.command("experiment")
def experiment_command(
    name: Annotated[
        str, typer.Argument(help="Which experiment: paper, lab, countermeasure or redteam.")
    ],
    out: Annotated[Path, typer.Option(help="Folder for data, models, detectors and the report.")],
    reference: Annotated[
        Path | None,
        typer.Option(
            help="lab: a clone of the published data, ../shared/lab-runs, or an imported "
            "dataset of real runs."
        ),
    ] = None,
    scale: Annotated[
        float, typer.Option(min=0.0, help="Multiply every count of simulated runs by this.")
    ] = 1.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random choice.")] = 0,
    train_runs: Annotated[
        int | None,
        typer.Option(
            min=1,
            help=f"Normal runs to train on, before --scale (paper: {EXPERIMENT_TRAIN_RUNS}, "
            f"the published 350; lab: {LAB_TRAIN_RUNS} per fold).",
        ),
    ] = None,
    tuning_runs: Annotated[
        int | None,
        typer.Option(
            min=1,
            help=f"Normal runs to calibrate on, before --scale (paper: {EXPERIMENT_TUNING_RUNS}, "
            f"the published 100; lab: {LAB_TUNING_RUNS} per fold).",
        ),
    ] = None,
    models: Annotated[str, typer.Option(help="paper: comma-separated models to compare.")] = (
        "paper,baseline,set,lloyd"
    ),
    folds: Annotated[int, typer.Option(min=2, help="lab: folds of the cross-validation.")] = 3,
    trials: Annotated[
        int, typer.Option(min=1, help="lab: identification candidates per fold.")
    ] = 300,
    epochs: Annotated[
        int | None, typer.Option(min=1, help="lab: training epochs (default: recommended).")
    ] = None,
    lighter_penalty: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="lab: weight where the simulation is lighter, identifying the lab to train on.",
        ),
    ] = LAB_LIGHTER_PENALTY,
    cautious_lighter_penalty: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="lab: the same, identifying the cautious lab whose runs calibrate the criteria.",
        ),
    ] = LAB_CAUTIOUS_LIGHTER_PENALTY,
    nested_penalties: Annotated[
        str,
        typer.Option(
            help="lab: comma-separated lighter penalties of the labs to train on that the "
            "nested choice also weighs, inside each fold.",
        ),
    ] = ",".join(f"{value:g}" for value in NESTED_PENALTIES),
    nested_cautious_penalties: Annotated[
        str,
        typer.Option(
            help="lab: the same, of the cautious labs to calibrate on (each at least the "
            "penalty trained on).",
        ),
    ] = ",".join(f"{value:g}" for value in NESTED_CAUTIOUS_PENALTIES),
    workers: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Worker processes (default: all cores): they simulate, and in `paper` train "
            "the models side by side and score with each as soon as it is trained.",
        ),
    ] = None,
    max_minutes: Annotated[
        float | None,
        typer.Option(min=0.0, help="paper: training time per model (default: each model's own)."),
    ] = None,
    detector: Annotated[
        str,
        typer.Option(
            help="countermeasure, redteam: the detector in the loop (a shipped name or a file)."
        ),
    ] = "default",
    preset: Annotated[
        str,
        typer.Option(help="countermeasure, redteam: the scenes' preset (a name or a file)."),
    ] = "sim",
    margins: Annotated[
        str,
        typer.Option(
            help="redteam: comma-separated margins of the white-box attackers (their p-value "
            "stays at least margin times the flag level)."
        ),
    ] = ",".join(f"{value:g}" for value in REDTEAM_MARGINS),
    grey_box: Annotated[
        str,
        typer.Option(
            help="redteam: the detector the grey-box attacker knows (a shipped name or a file; "
            "'none': no grey-box attacker)."
        ),
    ] = "paper-scenes",
    trust_weight: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="countermeasure, redteam: with the countermeasure, the ground a robot of no "
            "trust cedes, in polygon areas per robot (0: flags only; "
            f"{TRUST_DEFENCE.weight:g}: the defence docs/redteam.md measures).",
        ),
    ] = 0.0,
    trust_below: Annotated[
        float,
        typer.Option(
            help="countermeasure, redteam: trust falls below this many times the p-value a "
            "robot is flagged at (> 1).",
        ),
    ] = TRUST_DEFENCE.below,
    trust_fall: Annotated[
        float,
        typer.Option(
            help="countermeasure, redteam: the most a robot's trust may fall in one step, "
            "in (0, 1] (1: no limit).",
        ),
    ] = TRUST_DEFENCE.fall,
    trust_flag_below: Annotated[
        float,
        typer.Option(
            help="countermeasure, redteam: with trust, a robot is flagged only at or below "
            "this multiple of the p-value it would be flagged at, in (0, 1] (1: there; in "
            "between its trust falls to none and it stays in the swarm).",
        ),
    ] = TRUST_DEFENCE.flag_below,
    trust_confirm: Annotated[
        str | None,
        typer.Option(
            help="countermeasure, redteam: with trust and --trust-flag-below under 1, a second "
            "judge (a shipped name or a file) that flags a robot between the lower bar and "
            "the level; the white-box attackers know it too.",
        ),
    ] = None,
) -> None:
    """Run an experiment end to end and write its report: the paper's (simulated), the lab's
    (real runs, cross-validated) or the countermeasure's (an online detector in the loop, the
    flagged robots excluded). Rerun the same command to resume after an interrupt."""
    with _exit_on_error("experiment"):
        if name == "paper":
            report = run_experiment_with_progress(
                run_paper_experiment,
                out,
                scale=scale,
                seed=seed,
                train_runs=train_runs or EXPERIMENT_TRAIN_RUNS,
                tuning_runs=tuning_runs or EXPERIMENT_TUNING_RUNS,
                models=tuple(m.strip() for m in models.split(",") if m.strip()),
                workers=workers,
                max_minutes=max_minutes,
            )
        elif name == "lab":
            if reference is None:
                raise ConfigurationError(
                    "experiment lab: give --reference PATH (a clone of the published data or "
                    "../shared/lab-runs)"
                )
            report = run_experiment_with_progress(
                run_lab_experiment,
                out,
                reference=reference,
                folds=folds,
                seed=seed,
                train_runs=max(2, round((train_runs or LAB_TRAIN_RUNS) * scale)),
                tuning_runs=max(2, round((tuning_runs or LAB_TUNING_RUNS) * scale)),
                trials=trials,
                epochs=epochs,
                lighter_penalty=lighter_penalty,
                cautious_lighter_penalty=cautious_lighter_penalty,
                nested_penalties=parse_positive_numbers("--nested-penalties", nested_penalties),
                nested_cautious_penalties=parse_positive_numbers(
                    "--nested-cautious-penalties", nested_cautious_penalties
                ),
                workers=workers,
            )
        elif name == "countermeasure":
            report = run_experiment_with_progress(
                run_countermeasure_experiment,
                out,
                detector=detector,
                preset=preset,
                scale=scale,
                seed=seed,
                trust=_trust(
                    trust_weight, trust_below, trust_fall, trust_flag_below, trust_confirm
                ),
            )
            summaries = json.loads((report.parent / "countermeasure.json").read_text())["kinds"]
            for line in countermeasure_lines(summaries):
                typer.echo(line)
        elif name == "redteam":
            report = run_experiment_with_progress(
                run_redteam_experiment,
                out,
                detector=detector,
                preset=preset,
                scale=scale,
                seed=seed,
                margins=parse_positive_numbers("--margins", margins),
                grey_box=None if grey_box == "none" else grey_box,
                trust=_trust(
                    trust_weight, trust_below, trust_fall, trust_flag_below, trust_confirm
                ),
            )
            written = json.loads((report.parent / "redteam.json").read_text())
            for line in redteam_lines(written["attackers"], written["summaries"]):
                typer.echo(line)
        else:
            raise ConfigurationError(
                f"experiment: expected 'paper', 'lab', 'countermeasure' or 'redteam', got {name!r}"
            )
    typer.echo(f"report: {report}")


def _trust(
    weight: float, below: float, fall: float, flag_below: float, confirm: str | None
) -> Trust | None:
    """The countermeasure's trust weighting of ``--trust-weight``, ``--trust-below``,
    ``--trust-fall``, ``--trust-flag-below`` and ``--trust-confirm`` (None: flags only).

    Raises:
        ConfigurationError: a second judge without trust.
    """
    if weight <= 0 and confirm is not None:
        raise ConfigurationError(
            "--trust-confirm: the second judge decides inside the trust defence; give "
            "--trust-weight > 0 as well (the lab's 0.5)"
        )
    return Trust(weight, below, fall, flag_below, confirm) if weight > 0 else None


def main() -> None:
    """Entry point of the ``swarmguard`` console script."""
    app()
