"""What a build reports: per dataset and for the whole build, and the two texts made of it (the
``--dry-run`` plan and the table printed at the end)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lcprep.format.manifest import Manifest
from lcprep.format.names import SPLITS
from lcprep.pipeline.plan import Plan


@dataclass
class DatasetReport:
    name: str
    manifest: Manifest  # its bytes exactly as written (``data``): build.json pins their sha256
    shards_kept: int = 0


@dataclass
class BuildReport:
    out: Path | str  # a folder, or the URL the build was written to
    plan_text: str
    dry_run: bool = False
    already_complete: bool = False
    failed_inputs: list[dict[str, str]] = field(default_factory=list)  # drives dropped (--keep-going)
    warnings: list[str] = field(default_factory=list)  # drives' warning-level problems, one line each
    videos_fetched: int = 0  # remote SRC: videos copied into the input cache by this run
    units: int = 0
    units_resumed: int = 0
    frames_decoded: int = 0
    flows: int = 0
    crops: int = 0
    seconds: float = 0.0
    datasets: list[DatasetReport] = field(default_factory=list)
    pushed: Any = None  # lcprep.datasets.share.TransferReport of a build staged locally, then pushed
    undistort: dict[str, dict[str, Any]] = field(default_factory=dict)  # drive -> decision
    decoder_errors: dict[str, int] = field(default_factory=dict)  # drive -> libav error lines (damaged mp4)

    def records(self) -> list[dict[str, Any]]:
        from lcprep.datasets.stats import dataset_record

        return [dataset_record(d.manifest) for d in self.datasets]

    def empty_datasets(self) -> list[str]:
        """Datasets with no sample at all (the CLI exits non-zero unless --allow-empty)."""
        return [d.name for d in self.datasets if not d.manifest.total_samples]

    def dataset_warnings(self) -> list[str]:
        """What a user should not miss: an empty dataset, a split with no samples or with no
        lane change (a model trained or scored there learns or says nothing about LLC/RLC)."""
        out = []
        for rec in self.records():
            name = rec["dataset"]
            if not rec["total_samples"]:
                out.append(f"{name}: no samples written (every window skipped or none planned; see skip columns)")
                continue
            for split in SPLITS:
                info = rec["splits"].get(split, {})
                classes = info.get("classes", {})
                if not info.get("samples"):
                    out.append(f"{name}: the {split} split has no samples")
                elif not (classes.get("LLC", 0) + classes.get("RLC", 0)):
                    out.append(f"{name}: the {split} split has no lane changes (NLC only)")
        return out


def format_plan(plan: Plan) -> str:
    """The ``--dry-run`` report: the table ``lcprep stats`` prints, for windows not yet cut."""
    from lcprep.datasets.stats import format_table

    scales = ",".join(f"x{s}" for s in plan.scales)
    ttes = ",".join(str(t) for t in plan.ttes)
    head = (
        f"plan: {len(plan.drives)} drive(s), horizon {plan.horizon}, ROI {scales}, TTE {ttes} "
        "(windows do not depend on the ROI scale)"
    )
    return head + "\n" + format_table(plan.records())


def format_summary(report: BuildReport) -> str:
    """The table printed at the end of a build: samples per split and class, skips, time."""
    from lcprep.datasets.stats import format_table

    head = f"built {len(report.datasets)} dataset(s) in {report.out}"
    if report.already_complete:
        head = f"{report.out} already holds this build; nothing to do"
    lines = [head, format_table(report.records())]
    lines += [f"warning: {w}" for w in report.dataset_warnings()]
    from lcprep.prevention.undistort import format_decision

    lines += [f"undistort {name}: {format_decision(d)}" for name, d in sorted(report.undistort.items())]
    if report.decoder_errors:
        counts = ", ".join(f"{d} {n}" for d, n in sorted(report.decoder_errors.items()))
        lines.append(f"warning: mp4 decoder errors (damaged video; the decoder concealed them, frames kept; "
                     f"lcprep -v build shows libav's lines): {counts}")
    lines.append(
        f"units: {report.units} ({report.units_resumed} kept from an earlier run); "
        f"frames decoded: {report.frames_decoded}; crops: {report.crops}; flow fields: {report.flows}; "
        f"time: {report.seconds:.1f} s"
    )
    return "\n".join(lines)
