"""The README's commands and tables agree with the code."""

from pathlib import Path
import re

from cob_mpc_base.tools import paramdoc

ROOT = Path(__file__).resolve().parents[1]


def readme() -> str:
    """Return the README text."""
    return (ROOT / 'README.md').read_text(encoding='utf-8')


def test_parameter_tables_match_the_code():
    text = readme()
    m = re.search(r'<!-- params:begin -->\n(.*)<!-- params:end -->', text, re.S)
    assert m, 'README lost its parameter table markers'
    assert m.group(1) == paramdoc.markdown(), \
        'README parameter tables are stale: paste `python -m cob_mpc_base.tools.paramdoc`'


def test_ci_runs_the_readme_test_command():
    text = readme()
    assert '    make test ' in text and '    make demo ' in text
    ci = (ROOT / '.ci' / 'run').read_text()
    assert re.search(r'^make test$', ci, re.M), '.ci/run must call the README test command'


def test_readme_pictures_exist():
    for rel in re.findall(r'!\[[^\]]*\]\(([^)]+)\)', readme()):
        assert (ROOT / rel).exists(), f'README shows {rel}, which is missing'
