#!/usr/bin/env python3
"""Rewrite the README's generated parameter tables (between the params markers) from the code."""

from pathlib import Path
import re
import sys

from cob_mpc_base.tools import paramdoc

README = Path(__file__).resolve().parents[1] / 'README.md'


def main() -> int:
    """Replace the tables; print whether anything changed."""
    text = README.read_text(encoding='utf-8')
    new = re.sub(r'(<!-- params:begin -->\n).*(<!-- params:end -->)',
                 lambda m: m.group(1) + paramdoc.markdown() + m.group(2), text, flags=re.S)
    if new != text:
        README.write_text(new, encoding='utf-8')
    print('README parameter tables', 'updated' if new != text else 'already current')
    return 0


if __name__ == '__main__':
    sys.exit(main())
