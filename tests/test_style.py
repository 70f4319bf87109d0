"""The project's own rules for how its code reads (README, "Reading the code"): no function over 60 code
lines."""
import ast
import io
import pathlib
import tokenize

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAX_CODE_LINES = 60          # a function a reader can hold on one screen


def lines_with_code(source: str) -> set:
    """The numbers of the lines of ``source`` that hold a token of code (not only a comment or blank)."""
    code = set()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type not in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
                              tokenize.DEDENT, tokenize.ENDMARKER):
            code.update(range(token.start[0], token.end[0] + 1))
    return code


def code_lines(code: set, node: ast.AST) -> int:
    """Lines of ``node`` that hold code (``code``: lines_with_code of its file), its docstring left out."""
    lines = set(range(node.lineno, node.end_lineno + 1))
    body = getattr(node, "body", [])
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
            and isinstance(body[0].value.value, str):
        lines -= set(range(body[0].lineno, body[0].end_lineno + 1))
    return len(lines & code)


def long_functions(paths) -> list:
    out = []
    for path in paths:
        source = path.read_text(encoding="utf-8")
        code = lines_with_code(source)
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = code_lines(code, node)
                if n > MAX_CODE_LINES:
                    out.append(f"{path.name}:{node.lineno} {node.name} has {n} code lines")
    return out


def test_no_function_has_more_than_60_code_lines():
    assert long_functions(sorted(ROOT.glob("*.py")) + sorted((ROOT / "tests").glob("*.py"))) == []


def test_the_line_counter_counts_code_only():
    source = ('def f():\n    """Doc\n    string."""\n    # a comment\n\n'
              '    x = 1\n    return (x +\n            1)\n')
    assert code_lines(lines_with_code(source), ast.parse(source).body[0]) == 4  # def, x = 1, the return's two
