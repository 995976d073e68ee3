"""Demonstrations: head-camera RGB-D recordings of a person opening an element with the tracked UMI gripper."""

from artisg.demo.folder import (DEMO_FORMAT_VERSION, AnchorMarker, Demonstration, DemoError, DemoWriter,
                                load_demo)

__all__ = ["DEMO_FORMAT_VERSION", "AnchorMarker", "Demonstration", "DemoError", "DemoWriter", "load_demo"]
