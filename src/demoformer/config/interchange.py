"""The sections of demonstrations in and out: importing a user's own episodes (``demoformer
import``) and exporting a dataset to other formats (``demoformer export``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from demoformer.config.base import Section

ImportFormat = Literal["npz", "hdf5", "minari"]
ExportFormat = Literal["minari"]
IMPORT_FORMATS, EXPORT_FORMATS = get_args(ImportFormat), get_args(ExportFormat)


@dataclass
class ImportConfig(Section):
    """Importing a user's own demonstrations into a dataset folder (``demoformer import``)."""

    format: ImportFormat = "npz"
    """npz (obs_I, actions_I per episode), hdf5 (a group per episode) or minari (a dataset)."""
    task: str = ""
    """The Meta-World task the episodes show (required)."""
    origin: str = ""
    """Who made the episodes (default: the source's name); a task file is topped up only with
    episodes of the same origin."""


@dataclass
class ExportConfig(Section):
    """Exporting a dataset folder to another format (``demoformer export``)."""

    format: ExportFormat = "minari"
    """minari: one Minari dataset per task, under the output folder (a Minari datasets root)."""
    tasks: str = ""
    """Tasks to export (names, categories, SETTING:ROLE; default: every task file)."""
    namespace: str = "demoformer"
    """Minari namespace: dataset ids are NAMESPACE/TASK/EXPERT_KIND-v0."""
