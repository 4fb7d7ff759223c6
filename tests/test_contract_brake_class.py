"""The ACSL contracts' valve class (tpmgen.codegen.contracts, kept free of sympy) names the
same fault codes as the supervisor's reaction (tpmgen.symbolic.supervisor_reaction), each a
code of the fault enum."""

from tpmgen.codegen import contracts
from tpmgen.symbolic.supervisor import FAULT_VALUES
from tpmgen.symbolic.supervisor_reaction import BRAKE_FAULTS


def test_the_contracts_brake_class_is_the_reactions():
    assert contracts.BRAKE_FAULT_NAMES == BRAKE_FAULTS
    assert set(BRAKE_FAULTS) <= set(FAULT_VALUES) and "TPM_FAULT_NONE" not in BRAKE_FAULTS
    for name in BRAKE_FAULTS:
        assert f"ctrl->supervisor.fault == {name}" in contracts.BRAKE_CLASS


def test_the_fuzz_harness_brake_class_is_the_reactions():
    """The controller fuzz harness's invariant admits the brake band for the same codes."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "firmware_tests" / "fuzz" / "fuzz_controller.c").read_text()
    m = re.search(r"const int brake = \((.*?)\);", text, re.S)
    assert m
    assert tuple(re.findall(r"fault == (TPM_FAULT_\w+)", m.group(1))) == BRAKE_FAULTS
