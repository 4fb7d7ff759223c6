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
