"""The throughput report's Markdown (``throughput.md``, beside ``throughput.json``): the targets
beside their same-run Gymnasium yardsticks, every measurement, and where the profiled runs
(:mod:`benchmarks.run_profile`) spent their time."""

from __future__ import annotations

from typing import Any

from benchmarks.run_profile import BUCKETS


def _fmt_rate(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:,.2f}" if abs(value) < 100 else f"{value:,.0f}"


def _fmt_ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.3g}×"


def _met(value: bool | None) -> str:
    return "–" if value is None else ("met" if value else "NOT met")


def targets_table(result: dict[str, Any]) -> str:
    lines = [f"{'measurement':<48} {'rate':>12}  {'per CPU s':>12}  unit", "-" * 88]
    single, cartpole_single = result["single_env"], result["cartpole_single"]
    lines.append(f"{'single env (PettingZoo)':<48} {single['env_steps_per_s']:>12,.0f}  "
                 f"{single['env_steps_per_cpu_s']:>12,.0f}  env-steps/s")
    lines.append(f"{'CartPole-v1 single env (interleaved)':<48} {cartpole_single['env_steps_per_s']:>12,.0f}  "
                 f"{cartpole_single['env_steps_per_cpu_s']:>12,.0f}  env-steps/s")
    lines.append(f"{'single env / CartPole-v1 (median of pairs)':<48} {result['single_env_vs_cartpole']['ratio']:>12.3f}  "
                 f"{result['single_env_vs_cartpole']['ratio_cpu_time']:>12.3f}  x")
    for row in result["batch_core"]:
        workload = "" if row.get("workload", "random") == "random" else f", {row['workload']}"
        label = f"{row['backend']} batch {row['batch']} (record={row['record']}{workload})"
        lines.append(f"{label:<48} {row['robot_steps_per_s']:>12,.0f}  {row['robot_steps_per_cpu_s']:>12,.0f}  "
                     "robot-steps/s")
    cartpole = result["cartpole_vector"]
    label = f"CartPoleVectorEnv num_envs={cartpole['num_envs']}"
    lines.append(f"{label:<48} {cartpole['env_steps_per_s']:>12,.0f}  {cartpole['env_steps_per_cpu_s']:>12,.0f}  "
                 "env-steps/s")
    if result.get("compiled_vs_cartpole") is not None:
        versus = result["compiled_vs_cartpole"]
        lines.append(f"{'compiled core / CartPoleVectorEnv (median of pairs)':<48} "
                     f"{versus['ratio']:>12.2f}  {versus['ratio_cpu_time']:>12.2f}  x")
    lines.append("-" * 88)
    for name, target in result["targets"].items():
        stretch = ""
        if "stretch" in target:
            stretch = f" (stretch {target['stretch']:,}: {'met' if target['stretch_met'] else 'not met'})"
        beside = ""
        if target["yardstick"] is not None and name != "compiled_vs_cartpole_vector":
            beside = f"; {_fmt_ratio(target['ratio'])} {target['yardstick']}"
            if target["ratio_target"] is not None:
                beside += f" vs >= {target['ratio_target']}x: {_met(target['ratio_met'])}"
        lines.append(f"target {name}: {_fmt_rate(target['measured'])} vs >= {target['target']:,} {target['unit']}: "
                     f"{_met(target['met'])}{stretch}{beside}")
    load = result["load"]
    lines.append(f"load (1/5/15 min) before {load['before']}, after {load['after']}")
    for name, profile in (result.get("profile") or {}).items():
        shares = ", ".join(f"{b} {s:.0%}" for b, s in profile["shares"].items() if s >= 0.005)
        lines.append(f"profile {name} ({profile['wall_s']:.1f} s wall, {profile['total_s']:.1f} s profiled): {shares}")
    return "\n".join(lines)


_TARGET_NAMES = {
    "single_env": "single PettingZoo env",
    "batch_core_4096": "numpy batch core, batch 4096",
    "compiled_core_4096": "compiled core, batch 4096",
    "compiled_vs_cartpole_vector": "compiled core ÷ CartPoleVectorEnv, batch 4096 (env-steps)",
}


def render_markdown(result: dict[str, Any]) -> str:
    """``throughput.md``: the targets (absolute and beside the yardstick), the measurements, the
    pairs, the load, and the profile of the runs."""
    settings, machine, load = result["settings"], result["machine"], result["load"]
    lines = [
        "# Throughput",
        "",
        f"`{settings['command']}`, finished {result['finished_utc']} in {result['wall_s']:.0f} s"
        + (" (**--quick: a smoke run, not figures to quote**)" if settings["quick"] else "") + ".",
        f"Machine: {machine['platform']}, {machine['cpu_count']} CPUs, Python {machine['python']}, numpy "
        f"{machine['numpy']}, numba {machine['numba']}; measured pinned to core {machine['pinned_core']}. "
        f"**Load** (1/5/15 min averages, `os.getloadavg`): before {load['before']}, after {load['after']}.",
        "",
        "## Targets",
        "",
        "Each absolute figure beside a Gymnasium yardstick measured in the same run (machines and their load "
        "differ by more than 2× between runs; the ratios travel better).",
        "",
        "| target | measured | target | yardstick, same run | ratio to it | ratio target | met (absolute / ratio) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, t in result["targets"].items():
        if name == "compiled_vs_cartpole_vector":
            measured, target = f"**{_fmt_ratio(t['measured'])}**", f"≥ {t['target']}×"
            yardstick = f"{t['yardstick']}: {_fmt_rate(t['yardstick_measured'])} env-steps/s"
            lines.append(f"| {_TARGET_NAMES.get(name, name)} | {measured} (compiled "
                         f"{_fmt_rate(t['absolute'])} env-steps/s) | {target} | {yardstick} | – | – | {_met(t['met'])} |")
            continue
        stretch = f", stretch {t['stretch']:,}: {_met(t['stretch_met'])}" if "stretch" in t else ""
        yardstick = "–" if t["yardstick"] is None else f"{t['yardstick']}: {_fmt_rate(t['yardstick_measured'])} env-steps/s"
        ratio_target = "–" if t["ratio_target"] is None else f"≥ {t['ratio_target']}×"
        lines.append(f"| {_TARGET_NAMES.get(name, name)} | **{_fmt_rate(t['measured'])}** {t['unit']} | "
                     f"≥ {t['target']:,}{stretch} | {yardstick} | {_fmt_ratio(t['ratio'])} | {ratio_target} | "
                     f"{_met(t['met'])} / {_met(t['ratio_met'])} |")
    versus_single = result["single_env_vs_cartpole"]
    lines += [
        "",
        "Single env ÷ CartPole-v1, per pair: " + ", ".join(f"{p['ratio']:.3f}" for p in versus_single["pairs"])
        + f" (median {versus_single['ratio']:.3f}; by CPU time {versus_single['ratio_cpu_time']:.3f}).",
    ]
    if result.get("compiled_vs_cartpole") is not None:
        versus = result["compiled_vs_cartpole"]
        lines.append(f"Compiled core ÷ CartPoleVectorEnv at {versus['batch']}, per pair: "
                     + ", ".join(f"{p['ratio']:.2f}" for p in versus["pairs"]) + f" (median {versus['ratio']:.2f}, "
                     f"range {versus['ratio_min']:.2f}–{versus['ratio_max']:.2f}; by CPU time "
                     f"{versus['ratio_cpu_time']:.2f}).")
    lines += ["", "## Measurements", "", "| measurement | rate | per CPU second | unit |", "|---|---|---|---|"]
    single, cartpole_single, cartpole = result["single_env"], result["cartpole_single"], result["cartpole_vector"]
    lines.append(f"| single PettingZoo env (action {single['action']}) | {_fmt_rate(single['env_steps_per_s'])} | "
                 f"{_fmt_rate(single['env_steps_per_cpu_s'])} | env-steps/s |")
    lines.append(f"| Gymnasium CartPole-v1, single env, random actions | {_fmt_rate(cartpole_single['env_steps_per_s'])} | "
                 f"{_fmt_rate(cartpole_single['env_steps_per_cpu_s'])} | env-steps/s |")
    for row in result["batch_core"]:
        workload = "" if row["workload"] == "random" else f", {row['workload'].replace('_', '-')} ordering"
        lines.append(f"| {row['backend']} batch core, batch {row['batch']}, record={row['record']}{workload} | "
                     f"{_fmt_rate(row['robot_steps_per_s'])} | {_fmt_rate(row['robot_steps_per_cpu_s'])} | "
                     "robot-steps/s |")
    lines.append(f"| Gymnasium CartPoleVectorEnv, {cartpole['num_envs']} envs | {_fmt_rate(cartpole['env_steps_per_s'])} | "
                 f"{_fmt_rate(cartpole['env_steps_per_cpu_s'])} | env-steps/s |")
    compiled = result["compiled_core"]
    if compiled.get("available"):
        lines += ["", f"The compiled kernel loaded in {compiled['load_s']:.2f} s (numba {compiled['numba']})."]
    profiles = result.get("profile")
    lines += ["", "## Where a reproduce and a compare run spend their time", ""]
    if not profiles:
        lines.append("Not profiled in this run (`--no-run-profile`).")
    else:
        lines += [
            "Each run in a fresh Python process under cProfile (imports, the kernel's load and a fresh oracle cache "
            "included), its time split by `benchmarks.run_profile.bucket_profile`: a function's own time goes to the "
            "innermost enclosing function that names a bucket, except that what runs while a module is imported "
            "stays `imports` (exact one call level deep, estimated below it). Python threads are profiled too "
            "(SB3's model runs in a worker thread that takes turns with the main thread; their waits for each other "
            "are left out). "
            "cProfile slows Python-heavy code more than numpy or the compiled kernel, so the shares lean towards "
            "the Python parts.",
            "",
        ]
        for name, profile in profiles.items():
            lines += [f"### {name}", "", f"`{profile['command']}`: {profile['wall_s']:.1f} s wall (profiled), "
                      f"{profile['total_s']:.2f} s in the profile's buckets"
                      + (f" (and {profile['waiting_s']:.2f} s of threads waiting for each other, left out)"
                         if profile["waiting_s"] >= 0.005 else "")
                      + (f"; {profile['note']}" if "note" in profile else "")
                      + ".", "", "| bucket | seconds | share | costliest functions (own time in the bucket) |",
                      "|---|---|---|---|"]
            for bucket, seconds in profile["buckets"].items():
                top = "; ".join(f"`{label}` {s:.2f} s" for label, s in profile["top"][bucket][:3])
                lines.append(f"| {bucket} | {seconds:.2f} | {profile['shares'][bucket]:.1%} | {top} |")
            lines.append("")
        lines += ["Buckets:", ""] + [f"* `{b}`: {text}" for b, text in BUCKETS.items()]
    return "\n".join(lines) + "\n"
