"""The demo's report.md: every figure comes from the run that writes it."""

from __future__ import annotations

from typing import Any

import numpy as np

from vtlog.demo.plan import SEEN, UNSEEN, DemoPlan, DemoResult
from vtlog.replay.report import POLICIES, paired_table_lines


def _pct(value: Any) -> str:
    return "–" if value is None or (isinstance(value, float) and np.isnan(value)) else f"{100 * value:.1f}%"


def _num(value: Any) -> str:
    return "–" if value is None else f"{value:.2f}"


def _rule_sentence(rule: str) -> str:
    if rule == "interval":
        return (
            "The interval rule is the decision this demo writes: the network's own safe interval, read by its concept "
            "head from the touch its tactile Transformer's contact head sees (the pinch's peak and the slide's mean "
            "contact, learned from contact masks computed from the frames) and the class its object head sees."
        )
    return f"The {rule} rule is the decision this demo writes."


def _noise_verdict(f: dict[str, Any]) -> list[str]:
    """Which modality's noise moves the logits more, per sigma (the paper: the tactile one)."""
    noise = f.get("noise") or {}
    if "visual" not in noise or "tactile" not in noise:
        return []
    parts = []
    for sigma, cell in noise["tactile"].items():
        visual = noise["visual"].get(sigma)
        if visual is None:
            continue
        more = "tactile" if cell["difference"] > visual["difference"] else "visual"
        ratio = cell["difference"] / max(visual["difference"], 1e-12)
        parts.append(f"σ={sigma}: {more} ({ratio:.1f}x the tactile/visual ratio)")
    clipping = "clipped to 0..255 (the paper's protocol)" if f.get("noise_clipped") else (
        "not clipped to 0..255 (clipping shifts the mean of dark camera frames, a change beyond the noise; "
        "`vtlog noise --clip` gives the paper's protocol)"
    )  # fmt: skip
    return [
        f"Which modality's noise moves the logits more: {'; '.join(parts)}. The paper found the tactile noise "
        f"moving the outputs far more than the visual. The noise here is {clipping}.",
        "",
    ]


def _attention_lines(f: dict[str, Any]) -> list[str]:
    """The tactile rollout's mass inside the simulator's true contact region."""
    found = f.get("attention_in_contact") or {}
    if not found.get("contact") and not found.get("mean"):
        return []
    rows = []
    for name in ("pinch_tactile", "slide_tactile"):
        cells = [found.get(start, {}).get(name) for start in ("contact", "mean")]
        rows.append(f"| {name} | {_ratio(cells[0])} | {_ratio(cells[1])} |")
    return [
        "## Attention inside the contact",
        "",
        f"The ViViT's attention rollout on {f.get('contact_episodes', 0)} held-out grasps: its mass inside the "
        "simulator's true contact region (depth > 0.05 px) over that region's share of the frame (1.0: no more "
        "than its area). The replay's rollout starts from the output tokens the decision reads, each weighted by its "
        "predicted contact (a concept model's decision reads its tokens one by one); the plain rollout starts from "
        "the mean output token, as for a model whose embedding is that mean.",
        "",
        "| sequence | rollout as replay draws it | from the mean output token |",
        "|---|---|---|",
        *rows,
        "",
    ]


def _ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}x"


def report_markdown(result: DemoResult, plan: DemoPlan, quick: bool) -> str:
    f = result.figures
    out = result.out_dir
    lines = [
        "# vtlog demo report",
        "",
        f"Mode: {'quick' if quick else 'default'} — {plan.fruit_episodes} simulated grasps of {', '.join(SEEN)} "
        f"(a quarter held out), {plan.unseen_episodes} of {UNSEEN} (never trained on), their camera frames "
        f"{plan.camera_size[0]}x{plan.camera_size[1]}, and a ROS bag of {plan.bag_grasps} grasps; "
        f"a {plan.preset} ViViT trained {f['epochs']} epochs. Whole run: {f['wall_seconds']} s. "
        "All figures below were measured in this run.",
        "",
        "## Grasp-outcome accuracy",
        "",
        "| what | accuracy | chance |",
        "|---|---|---|",
        f"| held-out grasps of the seen fruits ({f['test_episodes']}; never trained on) | {_pct(f['test_outcome_accuracy'])} | 33.3% |",
        f"| grasps of the unseen {UNSEEN} (a class never trained on) | {_pct(f['unseen_outcome_accuracy'])} | 33.3% |",
        f"| best validation accuracy (seen fruits) | {_pct(f['best_validation_accuracy'])} | 33.3% |",
        f"| all replayed episodes ({f['replayed_episodes']}: held-out, {UNSEEN}, bag grasps) | {_pct(f['replay_outcome_accuracy'])} | 33.3% |",
        "",
        f"Seconds per training epoch: {', '.join(str(s) for s in f['epoch_seconds'])}.",
        "",
    ]
    groups = f.get("policies") or {}
    if groups:
        lines += [
            "## The learned decision against fixed thresholds",
            "",
            "Scored against the simulator's truth: a grasp succeeds when the chosen threshold lies in the object's "
            "true safe interval. Success is over every grasp (a declined grasp is a grasp not made); coverage = grasps "
            "made / grasps; distance = how far (px) chosen thresholds lie outside the true interval; ECE = calibration "
            "error of p(safe) (each rule's own). The baselines are learned from the same training labels as the model; "
            "the ceilings are chosen with hindsight on the grasps scored. "
            + _rule_sentence(f.get("decision_rule", "tactile"))
            + " The tactile rule reads the interval fitted to the training labels as a function of one hand-made "
            "number, the largest GelSight contact patch of the pinch (it grows with the object's stiffness and size); "
            "the blend rule averages the model's p(safe) with the per-class table's, read through the class the object "
            "head sees in the frames.",
            "",
        ]
        for group, title in (
            ("held_out_seen", f"held-out grasps of {', '.join(SEEN)}"),
            ("unseen", f"the unseen {UNSEEN}"),
        ):
            if group not in groups:
                continue
            policies = groups[group]
            grasps = next(iter(policies.values()))["grasps"]
            lines += [
                f"### {title} ({grasps} grasps)",
                "",
                "| policy | success | coverage | success of made | slip | damage | distance (px) | ECE |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for name, label in POLICIES.items():
                if name in policies:
                    p = policies[name]
                    lines.append(
                        f"| {label} | {_pct(p['success'])} | {_pct(p['coverage'])} | {_pct(p['success_made'])} "
                        f"| {p['slip']} | {p['damage']} | {_num(p['mean_distance'])} | {_num(p['ece'])} |"
                    )
            lines.append("")
            paired = (f.get("paired") or {}).get(group)
            if paired:
                lines += [*paired_table_lines(paired), ""]
    lines += [
        "## Decision latency",
        "",
        f"Median {f['median_decision_latency_ms']:.1f} ms per decision (embed the four sequences once, "
        f"score the 13 candidates 4..16 px in one head call), on this machine's CPU"
        + (f", replayed in {f['replay_processes']} processes." if f.get("replay_processes", 1) > 1 else "."),
        "",
        "## Noise sensitivity",
        "",
        "Mean over thresholds of the mean |noisy logit − clean logit| (and as a share of the clean logits).",
        "",
        "| modality | " + " | ".join(f"σ={s}" for s in next(iter(f["noise"].values()))) + " |",
        "|---|" + "---|" * len(next(iter(f["noise"].values()))),
    ]
    for modality, cells in f["noise"].items():
        lines.append(
            f"| {modality} | "
            + " | ".join(f"{c['difference']:.3f} ({_pct(c['share'])})" for c in cells.values())
            + " |"
        )
    lines += ["", *_noise_verdict(f), *_attention_lines(f), "## Files"]
    lines += [
        "",
        f"- episodes: `{result.episodes_dir}` (one MCAP per grasp; manifest `{result.episodes_dir / 'manifest.jsonl'}`); "
        f"the simulated sources in `{out / 'sources'}` keep only their truth sidecars unless `--keep-sources` "
        "(`vtlog export` rebuilds their images byte for byte from the episodes)",
        f"- replay: `{out / 'replay' / 'report.md'}`, decisions with `/replay/decision` in `{out / 'replay' / 'episodes'}`",
        f"- plots: {', '.join(f'`{p.relative_to(out)}`' for p in result.plots)}",
        f"- Rerun recording: `{result.recording}`"
        if result.recording
        else "- Rerun recording: not written (install vtlog[viz])",
        f"- Foxglove layout: `{result.foxglove_layout}`",
        "",
        "Open them:",
        "",
        f"    rerun {result.recording or out / 'demo.rrd'}",
        f"    # Foxglove: open {out / 'replay' / 'episodes'} files, then Layouts > Import {result.foxglove_layout}",
        "",
    ]
    return "\n".join(lines)
