"""OpenCL kernel sources (package data)."""
