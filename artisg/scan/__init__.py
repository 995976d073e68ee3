"""Posed RGB-D scans: the folder format shared by simulated and real scans, read with validation."""

from artisg.scan.folder import SCAN_FORMAT_VERSION, Scan, ScanFrame, ScanWriter, load_scan

__all__ = ["SCAN_FORMAT_VERSION", "Scan", "ScanFrame", "ScanWriter", "load_scan"]
