"""The generated C is formatted: the pinned clang-format, the repository's style, 100 columns,
and a header that documents every field and function of the ABI table."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from tpmgen.codegen import abi, format as c_format
from tpmgen.errors import ToolchainError

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"
STYLE_FILE = REPO / ".clang-format"


def c_sources():
    return sorted(p for p in GENERATED.rglob("*") if p.suffix in c_format.C_SUFFIXES)


def test_the_repository_style_is_the_one_generate_uses():
    assert STYLE_FILE.read_text(encoding="utf-8") == c_format.STYLE
    assert re.search(r"(?m)^ColumnLimit: 100$", c_format.STYLE)


def test_the_formatter_is_the_pinned_one():
    pyproject = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    assert f'"clang-format=={c_format.CLANG_FORMAT_VERSION}"' in pyproject
    out = subprocess.run([c_format.executable(), "--version"], capture_output=True, text=True).stdout
    assert f"clang-format version {c_format.CLANG_FORMAT_VERSION}" in out


def test_committed_c_is_clean_against_the_repository_style():
    files = c_sources()
    assert len(files) > 20
    proc = subprocess.run([c_format.executable(), f"--style=file:{STYLE_FILE}", "--dry-run", "--Werror",
                           *map(str, files)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:2000]


def test_no_generated_line_is_longer_than_100_characters():
    long_lines = []
    # Every file generate writes for people; its manifest (hashes for generate itself) is data.
    for path in sorted(p for p in GENERATED.rglob("*") if p.is_file() and p.name != ".tpmgen-manifest.json"):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if len(line) > 100:
                long_lines.append(f"{path.relative_to(REPO)}:{n}: {len(line)}")
    assert long_lines == []


def test_formatting_changes_only_layout(tmp_path):
    # Badly laid out C: the formatter moves whitespace and line breaks only, so the token
    # stream (what the compiler sees) is the same, and a second pass changes nothing.
    src = tmp_path / "t.c"
    text = ("#include \"b.h\"\n#include \"a.h\"\nstatic double f(double x){return x*2.0+1.0;}\n"
            "int g(int a,int b){if(a>b){return a-b;} return 0;}  /* a comment */\n")
    src.write_text(text)
    c_format.format_c_files([src])
    once = src.read_text()
    c_format.format_c_files([src])
    assert src.read_text() == once
    assert once.index('"b.h"') < once.index('"a.h"')        # includes keep their order

    def tokens(s):
        return re.findall(r"/\*.*?\*/|\w+|[^\s\w]", s, flags=re.S)

    assert tokens(once) == tokens(text)
    assert once != text


def test_files_other_than_c_are_left_alone(tmp_path):
    cmake = tmp_path / "CMakeLists.txt"
    cmake.write_text("set(X a  b)\n")
    assert c_format.format_c_files([cmake]) == []
    assert cmake.read_text() == "set(X a  b)\n"


def test_a_clang_format_of_another_version_is_a_clear_error():
    with pytest.raises(ToolchainError, match=r"clang-format: .*got version 18\.1\.8; expected 0\.0\.0"):
        c_format.executable("0.0.0")


@pytest.mark.parametrize("precision", ["double", "float"])
def test_header_documents_every_field_and_function(precision):
    header = (GENERATED / precision / "tpm.h").read_text(encoding="utf-8")
    lines = header.splitlines()
    for st in abi.STRUCTS:
        end = lines.index(f"}} {st.name};")
        begin = max(i for i in range(end) if lines[i] == "typedef struct {")
        for f in st.fields:
            assert f.doc.strip(), f"{st.name}.{f.name} has no doc in the ABI table"
            decl = abi.c_field(f)
            at = [i for i in range(begin, end) if lines[i].strip() == decl]
            assert at, f"{st.name}.{f.name}: {decl!r} not in tpm.h"
            above = lines[at[0] - 1].strip()
            assert above.endswith("*/"), f"{st.name}.{f.name}: no comment above it"
            first_words = f.doc.split()[0]
            block = " ".join(lines[at[0] - k].strip() for k in range(3, 0, -1))
            assert first_words in block, f"{st.name}.{f.name}: the comment is not its doc"
    for fn in abi.FUNCTIONS:
        i = next(i for i, line in enumerate(lines) if line.startswith(f"tpm_status {fn.name}("))
        assert lines[i - 1].strip() == "*/", fn.name
        start = max(j for j in range(i) if lines[j].startswith("/*"))
        comment = " ".join(line.strip(" */") for line in lines[start:i])
        assert fn.doc.split()[0] in comment, fn.name
        for a in fn.args:
            assert re.search(rf"(?m)^ \*   {a.name} \(", "\n".join(lines[start:i])), f"{fn.name}: {a.name}"
