"""C code generation: printer, ABI table, specification, rendering and builds."""
