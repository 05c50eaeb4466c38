#!/usr/bin/env python3
"""Thin launch script: the same as `ros2 run dart_bringup session`."""

import sys

from dart_bringup.session import main

if __name__ == "__main__":
    sys.exit(main())
