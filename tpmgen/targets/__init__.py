"""Builds, toolchains, emulated-target runs, verification and static checks of generated C."""
