"""Spectral tremor reports: building the JSON and rendering it as HTML or PDF."""

from tremorlab.reports.build import (
    POWER_CONVENTION,
    SCHEMA_VERSION,
    build_report,
    build_report_from_file,
)
from tremorlab.reports.params import ReportParams

__all__ = [
    "POWER_CONVENTION",
    "SCHEMA_VERSION",
    "ReportParams",
    "build_report",
    "build_report_from_file",
]
