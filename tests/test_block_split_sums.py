"""The block printer computes each long nested sum of a statement into a temporary of its own
(tpmgen.codegen.blocks._SplittingPrinter), so that Frama-C Eva's alarm terms stay small, with
the operations and their order unchanged; a sum under a Piecewise branch stays in place."""

from __future__ import annotations

import shutil
import subprocess

import pytest
import sympy as sp

from tpmgen.codegen.blocks import SPLIT_SUM_CHARS, print_block
from tpmgen.codegen.printer import PRECISIONS
from tpmgen.model.block import Block

a, b, c, d, e, h0 = sp.symbols("a b c d e h0", real=True)
LONG = a * b + a * c + b * c + a * d + b * d + c * d + a * e + b * e + c * e + d * e + sp.Rational(1, 3)
EXPRS = (sp.sin(e) * LONG + d, sp.Piecewise((e * LONG, a > 0), (d, True)), h0 * (a + b))
BLOCK = Block("split_probe", "test", "probe", (a, b, c, d, e, h0), EXPRS, cse=False)


def test_a_long_nested_sum_gets_its_own_temporary_and_one_under_a_branch_does_not():
    printed = print_block(BLOCK, PRECISIONS["double"])
    temps = {name: code for _, name, code in printed.temporaries}
    outs = [code for _, _, code in printed.outputs]
    # The input named h0 is not reused as a temporary's name.
    assert list(temps) == ["h1"] and len(temps["h1"]) > SPLIT_SUM_CHARS
    assert outs[0].replace(" ", "") == "d+h1*sin(e)"
    # Under the branch the sum is evaluated only where a > 0: written out in place.
    assert "h1" not in outs[1] and temps["h1"].replace(" ", "") in outs[1].replace(" ", "")
    assert outs[2].replace(" ", "") == "h0*(a+b)"


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")
def test_the_split_statement_computes_the_same_bits(tmp_path):
    printed = print_block(BLOCK, PRECISIONS["double"])
    temps = "".join(f"    const double {n} = {code};\n" for _, n, code in printed.temporaries)
    whole = FirmwarePrinter_whole()
    src = tmp_path / "p.c"
    src.write_text(
        "#include <math.h>\n#include <stdio.h>\n#include <string.h>\n#include <stdlib.h>\n"
        "int main(void) {\n  unsigned long bad = 0; srand(7);\n  for (int k = 0; k < 20000; ++k) {\n"
        "    double a = rand() / 1e5 - 1e4, b = rand() / 3e6 - 300, c = rand() / 7e3, d = rand() / 1e9,"
        " e = rand() / 2e8 - 5, h0 = 1.0;\n"
        + temps + f"    double split = {printed.outputs[0][2]};\n    double plain = {whole};\n"
        "    if (memcmp(&split, &plain, sizeof split)) ++bad;\n  }\n  printf(\"%lu\\n\", bad);\n  return 0;\n}\n")
    exe = tmp_path / "p"
    subprocess.run(["gcc", "-O2", "-ffp-contract=off", str(src), "-o", str(exe), "-lm"], check=True)
    assert subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.strip() == "0"


def FirmwarePrinter_whole():
    from tpmgen.codegen.printer import FirmwarePrinter
    return FirmwarePrinter(PRECISIONS["double"]).doprint(EXPRS[0])
