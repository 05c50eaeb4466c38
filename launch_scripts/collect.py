#!/usr/bin/env python3
"""Thin launch script: the same as `ros2 run dart_bringup collect`."""

import sys

from dart_bringup.collect import main

if __name__ == "__main__":
    sys.exit(main())
