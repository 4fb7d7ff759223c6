"""The robot's mathematics, written once in sympy.

Each module builds expressions over named parameter symbols (so that identities can be
proven symbolically) and offers ``constants(rig)`` to substitute a rig's values (so that
code is generated with the rig baked in). Nothing here imports anything of tpmgen but
``config``.
"""
