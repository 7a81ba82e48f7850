"""The study's figures (the paper's Fig. 1 to 4) and table, read from the runs' files; needs ``sb3-xddpg[study]``."""

import glob
import json
import os
import warnings
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display needed

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

# One colour per curve, fixed so that every figure uses the same for the same method.
COLORS = {
    ("XDDPG", "agent"): "tab:red",
    ("XDDPG", "champion"): "tab:orange",
    ("AEDDPG", "agent"): "tab:blue",
    ("DDPG", "agent"): "tab:green",
    ("ARS", "agent"): "tab:purple",
    ("GA", "champion"): "tab:gray",
    ("XTD3", "agent"): "tab:brown",
    ("XTD3", "champion"): "tab:pink",
    ("AETD3", "agent"): "tab:cyan",
    ("TD3", "agent"): "tab:olive",
}
LABELS = {
    ("XDDPG", "agent"): "X-DDPG DDPG agent",
    ("XDDPG", "champion"): "X-DDPG champion",
    ("AEDDPG", "agent"): "AE-DDPG",
    ("DDPG", "agent"): "DDPG (SB3)",
    ("ARS", "agent"): "ARS (sb3-contrib)",
    ("GA", "champion"): "GA champion",
    ("XTD3", "agent"): "X-TD3 TD3 agent",
    ("XTD3", "champion"): "X-TD3 champion",
    ("AETD3", "agent"): "AE-TD3",
    ("TD3", "agent"): "TD3 (SB3)",
}
SEED_MARKERS = "osD^vP*X"


def load_runs(out: str) -> dict[str, pd.DataFrame]:
    """
    Read every run under ``out`` (``<env>/<algorithm>/seed_<seed>/``), complete or not.

    :param out: Results folder of :func:`~sb3_xddpg.study.runner.run_study`
    :return: ``finals`` (a row per complete run and member), ``curves``, ``distributions`` and ``generations`` frames
    """
    tables: dict[str, list[pd.DataFrame]] = {"curves": [], "distributions": [], "generations": []}
    finals: list[dict[str, Any]] = []
    for run_dir in sorted(glob.glob(os.path.join(out, "*", "*", "seed_*"))):
        env = os.path.basename(os.path.dirname(os.path.dirname(run_dir)))
        algorithm = os.path.basename(os.path.dirname(run_dir))
        seed = int(os.path.basename(run_dir).split("_", 1)[1])
        for name, file in (
            ("curves", "curve.csv"),
            ("distributions", "distributions.csv"),
            ("generations", "generations.csv"),
        ):
            path = os.path.join(run_dir, file)
            if os.path.exists(path) and os.path.getsize(path) > 0:
                frame = pd.read_csv(path)
                if len(frame):
                    tables[name].append(frame.assign(env=env, algorithm=algorithm, seed=seed))
        final_path = os.path.join(run_dir, "final.json")
        if os.path.exists(final_path):
            with open(final_path) as handle:
                final = json.load(handle)
            for member, dist in final["distributions"].items():
                finals.append(
                    dict(
                        env=env,
                        algorithm=algorithm,
                        seed=seed,
                        member=member,
                        budget=final["budget"],
                        env_steps=final["env_steps"],
                        eval_steps=final["eval_steps"],
                        generations=final["generations"],
                        train_wall_s=final["train_wall_s"],
                        mean=dist["mean"],
                        std=dist["std"],
                        n_episodes=dist["n_episodes"],
                    )
                )
    result = {name: pd.concat(frames, ignore_index=True) if frames else pd.DataFrame() for name, frames in tables.items()}
    result["finals"] = pd.DataFrame(finals)
    return result


def _envs(data: dict[str, pd.DataFrame], algorithms: list[str] | None = None) -> list[str]:
    """:return: The envs with data (of one of ``algorithms`` if given), sorted"""
    envs: set[str] = set()
    for frame in data.values():
        if len(frame):
            if algorithms is not None:
                frame = frame[frame["algorithm"].isin(algorithms)]
            envs.update(frame["env"].unique())
    return sorted(envs)


def _subplots(n_rows: int, n_cols: int, title: str) -> tuple[Any, np.ndarray]:
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(6.2 * n_cols, 4.4 * n_rows), squeeze=False)
    fig.suptitle(title, fontsize=13)
    return fig, axes


def _save(fig: Any, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _empty(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="gray")


def figure_1(data: dict[str, pd.DataFrame], path: str) -> str:
    """
    Fig. 1: mean and best scalar fitness of the GA population per generation (mean and range over seeds), per env.

    :param data: Output of :func:`load_runs`
    :param path: PNG file to write
    :return: ``path``
    """
    envs = _envs(data, ["GA"])
    fig, axes = _subplots(1, max(1, len(envs)), "Fig. 1 - GA: scalar fitness (mean of the evaluation episodes) per generation")
    generations = data["generations"]
    for ax, env in zip(axes[0][: len(envs)], envs, strict=True):
        frame = (
            generations[(generations["env"] == env) & (generations["algorithm"] == "GA")] if len(generations) else generations
        )
        if not len(frame):
            _empty(ax, "no GA generations")
        for column, color, label in (("best_fitness", "tab:red", "best"), ("mean_fitness", "tab:blue", "mean")):
            if not len(frame):
                break
            table = frame.pivot_table(index="generation", columns="seed", values=column)
            ax.plot(
                table.index, table.mean(axis=1), color=color, label=f"{label} scalar fitness (mean of {table.shape[1]} seeds)"
            )
            ax.fill_between(
                table.index, table.min(axis=1), table.max(axis=1), color=color, alpha=0.2, label=f"{label}: seed range"
            )
        ax.set(title=env, xlabel="generation", ylabel="scalar fitness (episode return)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        if len(frame):
            ax.legend(fontsize=8)
    return _save(fig, path)


def _scatter_panel(ax: Any, frame: pd.DataFrame, color_by: str, title: str) -> None:
    """Scalar fitness (x) against the distribution's mean +- std (y); below the diagonal = overestimated."""
    if not len(frame):
        _empty(ax, "no records")
        ax.set_title(title, fontsize=10)
        return
    groups = list(frame.groupby(color_by))
    palette = {"GA": "tab:gray", "XDDPG": "tab:red"}
    for k, (key, group) in enumerate(groups):
        color = palette.get(key, f"C{k}") if color_by == "algorithm" else f"C{k}"
        for seed, by_seed in group.groupby("seed"):
            marker = SEED_MARKERS[int(seed) % len(SEED_MARKERS)]
            ax.errorbar(
                by_seed["scalar_fitness"],
                by_seed["mean"],
                yerr=by_seed["std"],
                fmt=marker,
                color=color,
                alpha=0.75,
                markersize=5,
                capsize=2,
                label=f"{key if color_by == 'algorithm' else 'seed'} {'seed ' if color_by == 'algorithm' else ''}{seed}",
            )
        injected = group[group["injected"] == 1]
        if len(injected):
            ax.scatter(injected["scalar_fitness"], injected["mean"], s=140, facecolors="none", edgecolors="black", zorder=3)
    if (frame["injected"] == 1).any():
        ax.scatter([], [], s=140, facecolors="none", edgecolors="black", label="injected DDPG actor")
    low = float(min(frame["scalar_fitness"].min(), (frame["mean"] - frame["std"]).min()))
    high = float(max(frame["scalar_fitness"].max(), (frame["mean"] + frame["std"]).max()))
    ax.plot([low, high], [low, high], "k--", lw=1, label="true mean = scalar fitness")
    gaps = ", ".join(f"{key}: {group['gap'].mean():+.1f}" for key, group in frame.groupby("algorithm"))
    n = int(frame["n_episodes"].iloc[0])
    ax.set_title(f"{title}\nmean overestimation gap (scalar - true mean) {gaps}", fontsize=10)
    ax.set(xlabel="scalar fitness (episode return)", ylabel=f"{n}-episode mean +- std (episode return)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)


def _distribution_figure(data: dict[str, pd.DataFrame], algorithms: list[str], title: str, path: str) -> str:
    envs = _envs(data, algorithms)
    dist = data["distributions"]
    fig, axes = _subplots(max(1, len(envs)), 2, title)
    for row, env in enumerate(envs):
        frame = dist[(dist["env"] == env) & dist["algorithm"].isin(algorithms)] if len(dist) else dist
        color_by = "algorithm" if len(algorithms) > 1 else "seed"
        last = frame[frame["kind"] == "population"] if len(frame) else frame
        if len(last):
            # The last generation each run estimated (the final population).
            last = last[last["generation"] == last.groupby(["algorithm", "seed"])["generation"].transform("max")]
        _scatter_panel(axes[row, 0], last, color_by, f"{env}: (a) last generation's population")
        best = frame[frame["kind"] == "best"] if len(frame) else frame
        _scatter_panel(axes[row, 1], best, color_by, f"{env}: (b) best individuals in evolution history")
    return _save(fig, path)


def figure_2(data: dict[str, pd.DataFrame], path: str) -> str:
    """
    Fig. 2: GA individuals' fitness distribution (mean +- std) against their scalar fitness, (a) the last
    generation and (b) the best in history; points below the diagonal are overestimated.

    :param data: Output of :func:`load_runs`
    :param path: PNG file to write
    :return: ``path``
    """
    return _distribution_figure(data, ["GA"], "Fig. 2 - GA: fitness distribution vs scalar fitness", path)


def figure_3(data: dict[str, pd.DataFrame], path: str) -> str:
    """
    Fig. 3: as Fig. 2 for the GA and X-DDPG together; circled points are the injected DDPG actors.

    :param data: Output of :func:`load_runs`
    :param path: PNG file to write
    :return: ``path``
    """
    return _distribution_figure(
        data, ["GA", "XDDPG"], "Fig. 3 - fitness distribution vs scalar fitness, GA (no Gradient Bias) vs X-DDPG", path
    )


def _on_grid(frame: pd.DataFrame, x: str, grid: np.ndarray) -> np.ndarray:
    """:return: ``(n_seeds, len(grid))`` last value at or before each grid point (NaN outside a seed's range)"""
    rows = []
    for _, by_seed in frame.groupby("seed"):
        by_seed = by_seed.sort_values(x)
        xs, ys = by_seed[x].to_numpy(), by_seed["mean"].to_numpy()
        index = np.searchsorted(xs, grid, side="right") - 1
        values = np.where(index >= 0, ys[np.clip(index, 0, None)], np.nan)
        values[grid > xs.max()] = np.nan
        rows.append(values)
    return np.asarray(rows)


def figure_4a(data: dict[str, pd.DataFrame], path: str) -> str:
    """
    Fig. 4a: return of each algorithm's agent and champion against env steps (all counted) and training wall-clock
    (measurement excluded); mean and range over seeds.

    :param data: Output of :func:`load_runs`
    :param path: PNG file to write
    :return: ``path``
    """
    envs = _envs(data)
    curves = data["curves"]
    fig, axes = _subplots(max(1, len(envs)), 2, "Fig. 4a - noise-free evaluation return during training")
    for row, env in enumerate(envs):
        frame = curves[curves["env"] == env] if len(curves) else curves
        for col, (x, xlabel) in enumerate(
            (("timesteps", "environment steps (all counted)"), ("wall_s", "training wall-clock (s)"))
        ):
            ax = axes[row, col]
            if not len(frame):
                _empty(ax, "no curves")
            for key in COLORS:
                part = frame[(frame["algorithm"] == key[0]) & (frame["member"] == key[1])] if len(frame) else frame
                if not len(part):
                    continue
                grid = np.linspace(0, part[x].max(), 200)
                values = _on_grid(part, x, grid)
                with warnings.catch_warnings():  # grid points past every seed's end are all-NaN columns
                    warnings.simplefilter("ignore", RuntimeWarning)
                    mean, low, high = np.nanmean(values, axis=0), np.nanmin(values, axis=0), np.nanmax(values, axis=0)
                ax.plot(
                    grid,
                    mean,
                    color=COLORS[key],
                    label=f"{LABELS[key]} ({len(values)} seeds)",
                    ls="--" if key[0] == "GA" else "-",
                )
                ax.fill_between(grid, low, high, color=COLORS[key], alpha=0.15)
            n = int(frame["n_episodes"].iloc[0]) if len(frame) else 0
            ax.set(title=env, xlabel=xlabel, ylabel=f"mean return of {n} noise-free episodes")
            if x == "wall_s":  # runs differ in speed by 10-100x: linear near 0, logarithmic beyond 10 s
                ax.set_xscale("symlog", linthresh=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    return _save(fig, path)


def figure_4b(data: dict[str, pd.DataFrame], path: str) -> str:
    """
    Fig. 4b: X-DDPG's best individuals in history (scalar fitness, distribution) and its agent's return, over steps.

    :param data: Output of :func:`load_runs`
    :param path: PNG file to write
    :return: ``path``
    """
    envs = _envs(data, ["XDDPG"])
    dist, curves = data["distributions"], data["curves"]
    fig, axes = _subplots(1, max(1, len(envs)), "Fig. 4b - X-DDPG: best individuals in history vs its DDPG agent")
    for ax, env in zip(axes[0][: len(envs)], envs, strict=True):
        best = dist[(dist["env"] == env) & (dist["algorithm"] == "XDDPG") & (dist["kind"] == "best")] if len(dist) else dist
        agent = (
            curves[(curves["env"] == env) & (curves["algorithm"] == "XDDPG") & (curves["member"] == "agent")]
            if len(curves)
            else curves
        )
        if len(agent):
            grid = np.linspace(0, agent["timesteps"].max(), 200)
            values = _on_grid(agent, "timesteps", grid)
            ax.plot(
                grid,
                np.nanmean(values, axis=0),
                color="tab:red",
                label=f"DDPG agent, {int(agent['n_episodes'].iloc[0])}-episode mean",
            )
            ax.fill_between(
                grid,
                np.nanmin(values, axis=0),
                np.nanmax(values, axis=0),
                color="tab:red",
                alpha=0.15,
                label="agent: seed range",
            )
        for seed, by_seed in best.groupby("seed") if len(best) else []:
            marker = SEED_MARKERS[int(seed) % len(SEED_MARKERS)]
            ax.errorbar(
                by_seed["timesteps"],
                by_seed["mean"],
                yerr=by_seed["std"],
                fmt=marker,
                color="tab:orange",
                capsize=2,
                label=f"best in history: {int(by_seed['n_episodes'].iloc[0])}-episode mean +- std, seed {seed}",
            )
            ax.scatter(by_seed["timesteps"], by_seed["scalar_fitness"], marker="_", s=160, color="black", zorder=3)
        if len(best):
            ax.scatter([], [], marker="_", s=160, color="black", label="best in history: scalar fitness")
        if not len(best) and not len(agent):
            _empty(ax, "no X-DDPG data")
        ax.set(title=env, xlabel="environment steps (all counted)", ylabel="episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def results_table(data: dict[str, pd.DataFrame]) -> str:
    """
    The markdown table: per env, algorithm and member, the final mean over seeds +- its std, the within-run std, the
    overestimation gaps, env steps, generations and training wall time.

    :param data: Output of :func:`load_runs`
    :return: The table as markdown
    """
    finals, dist = data["finals"], data["distributions"]
    header = (
        "| env | algorithm | member | seeds | final return: mean +- std over seeds | within-run std | "
        "best-in-history gap (n) | last-population gap | env steps | generations | training wall (s) |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
    )
    if not len(finals):
        return header
    lines = []
    order = {name: i for i, name in enumerate(["XDDPG", "GA", "AEDDPG", "DDPG", "ARS", "XTD3", "AETD3", "TD3"])}
    keys = sorted(finals.groupby(["env", "algorithm", "member"]).groups, key=lambda k: (k[0], order.get(k[1], 99), k[2]))
    for env, algorithm, member in keys:
        rows = finals[(finals["env"] == env) & (finals["algorithm"] == algorithm) & (finals["member"] == member)]
        best_gap = last_gap = "-"
        if len(dist) and member == "champion":
            mine = dist[(dist["env"] == env) & (dist["algorithm"] == algorithm) & dist["seed"].isin(rows["seed"])]
            best = mine[mine["kind"] == "best"]
            if len(best):
                best_gap = f"{best['gap'].mean():+.1f} ({len(best)})"
            pop = mine[mine["kind"] == "population"]
            if len(pop):
                pop = pop[pop["generation"] == pop.groupby("seed")["generation"].transform("max")]
                last_gap = f"{pop['gap'].mean():+.1f}"
        steps = rows["env_steps"]
        steps_text = (
            f"{int(steps.iloc[0])}" if steps.nunique() == 1 else f"{int(steps.mean())} ({int(steps.min())}-{int(steps.max())})"
        )
        generations = f"{rows['generations'].mean():.1f}" if rows["generations"].max() > 0 else "-"
        lines.append(
            f"| {env} | {algorithm} | {member} | {len(rows)} | {rows['mean'].mean():.1f} +- {rows['mean'].std(ddof=0):.1f} | "
            f"{rows['std'].mean():.1f} | {best_gap} | {last_gap} | {steps_text} | {generations} | "
            f"{rows['train_wall_s'].mean():.0f} |"
        )
    return header + "\n".join(lines) + "\n"


def write_report(out: str, figures_dir: str | None = None, table_path: str | None = None) -> dict[str, str]:
    """
    Draw the four figures and write the table from the runs under ``out``.

    :param out: Results folder of :func:`~sb3_xddpg.study.runner.run_study`
    :param figures_dir: Folder of the PNG files (None: ``<out>/figures``)
    :param table_path: Markdown file of the table (None: ``<out>/table.md``)
    :return: ``{name: path}`` of every file written
    """
    figures_dir = figures_dir or os.path.join(out, "figures")
    table_path = table_path or os.path.join(out, "table.md")
    os.makedirs(figures_dir, exist_ok=True)
    data = load_runs(out)
    paths = {
        "fig1": figure_1(data, os.path.join(figures_dir, "fig1_ga_fitness.png")),
        "fig2": figure_2(data, os.path.join(figures_dir, "fig2_ga_distributions.png")),
        "fig3": figure_3(data, os.path.join(figures_dir, "fig3_ga_vs_xddpg_distributions.png")),
        "fig4a": figure_4a(data, os.path.join(figures_dir, "fig4a_learning_curves.png")),
        "fig4b": figure_4b(data, os.path.join(figures_dir, "fig4b_xddpg_best_vs_agent.png")),
    }
    os.makedirs(os.path.dirname(os.path.abspath(table_path)), exist_ok=True)
    with open(table_path, "w") as file:
        file.write(results_table(data))
    paths["table"] = table_path
    return paths
