"""Planned in DESIGN.md; built by a later issue."""
