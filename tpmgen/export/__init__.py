"""Export of the firmware to other tools: FMI co-simulation units (tpmgen.export.fmu)."""

# What an FMU can hold.
WHATS = ("controller", "plant", "closed-loop")
