"""The access token from a real page (issue 18, part 8): a chromium tab of a server with a
token shows its own *access token* field and *unlock* button first in the panel; after
the token is typed and *unlock* pressed, the tab may edit, and the field is gone."""

from __future__ import annotations

from browser_util import app_tab, label_row, served_app, visible_input, wait_until


def test_a_tab_unlocks_with_the_token():
    with served_app(paused=True) as app:
        app.guard.token = "browser-token-5678"
        with app_tab(app) as pg:
            pg.get_by_text("access token").first.wait_for(timeout=90_000)
            assert not app.guard.authorized
            visible_input(label_row(pg, "access token")).fill("browser-token-5678")
            pg.get_by_role("button", name="unlock").click()
            wait_until(lambda: app.guard.authorized, 30, "the tab unlocked")
            pg.get_by_text("Unlocked").first.wait_for(timeout=30_000)
            pg.get_by_text("access token").first.wait_for(state="hidden", timeout=30_000)
