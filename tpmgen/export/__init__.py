"""Export of the firmware to other tools: FMI co-simulation units (tpmgen.export.fmu)."""
