"""Number boxes that commit on Enter or blur, not per keystroke (``number_entry.js``).

viser's number inputs, and the box beside every slider, send the server a value on every
keystroke (typing 100000 applies 1, 10, 100, 1000 and 10000 on the way) and drop an "e",
so ``1e5`` cannot be typed. :func:`install` adds one HTML element to the panel that runs
``number_entry.js`` in the page: it keeps the typing in the box and hands viser one value
on Enter or when the box loses focus (see the script's header). It also widens the box
beside each slider so six digits show.

viser renders HTML elements with ``innerHTML``, which does not run ``<script>`` tags; the
script runs from the ``onerror`` handler of an image whose source is an empty data URL
(it never loads, so the handler runs once, without a network request or a console error).
"""

from __future__ import annotations

import html
from pathlib import Path

SCRIPT = Path(__file__).with_name("number_entry.js")

#: The slider's companion box is 3 rem wide in viser (100000 shows as "10000(").
STYLE = (
    "<style>.mantine-Slider-root ~ .mantine-NumberInput-root"
    "{width:4.8rem !important;min-width:4.8rem}</style>"
)


def element_html() -> str:
    """The HTML that installs the script (idempotent in the page: once per tab)."""
    js = SCRIPT.read_text(encoding="utf-8")
    return f'{STYLE}<img alt="" src="data:," style="display:none" onerror="{html.escape(js)}">'


def install(gui):
    """Add the element to ``gui`` (a viser GUI API) and return its handle."""
    return gui.add_html(element_html())
