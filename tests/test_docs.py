"""The snippets of docs/ecosystem.md run as written (those not marked as not run)."""

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "ecosystem.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
RUN = [b for b in BLOCKS if not b.startswith("# not run")]


def test_the_page_has_its_snippets():
    assert len(BLOCKS) == 10 and len(RUN) == 7


@pytest.mark.parametrize("code", RUN, ids=[f"block{i}" for i in range(len(RUN))])
def test_snippet_runs(code, capsys):
    for module in re.findall(r"^(?:from|import) (\w+)", code, flags=re.M):
        pytest.importorskip(module)
    exec(compile(code, str(DOC), "exec"), {"__name__": "__snippet__"})  # noqa: S102
    out = capsys.readouterr().out
    if "swarm_edge_error_mean" in code:  # the shapes the page says it prints
        printed = out.replace("torch.Size([", "(").replace("])", ")").split("\n")
        assert printed[:2] == ["(50, 6)", "(50, 6, 14)"], out
    if "SwarmTorchRLEnv" in code:
        printed = out.replace("torch.Size([", "(").replace("])", ")").strip()
        assert printed == "(8, 40, 6, 29) (8, 40, 6, 14)", out
