"""Geometry stage: 3-D landmarks -> vertebral node sets (primary poses, secondary points) per step."""
