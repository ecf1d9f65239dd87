"""The landing page's form and the offline docs in headless Chromium, as a person uses them."""

from __future__ import annotations

import pytest

from tests.support.browser import CHROMIUM, chromium

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def page():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.exists():
        pytest.skip("no Chromium (scripts/ensure-chromium.sh installs it)")
    with sync_api.sync_playwright() as p, chromium(p, {"width": 1200, "height": 900}) as context:
        # no request may leave the machine: everything the pages need comes from the service
        outside: list[str] = []

        def guard(route):
            url = route.request.url
            if url.startswith(("http://127.0.0.1", "data:", "blob:")):
                route.continue_()
            else:
                outside.append(url)
                route.abort()

        context.route("**/*", guard)
        pg = context.new_page()
        pg.outside_requests = outside
        yield pg


def test_form_computes_the_joints(page, live_server, model):
    page.goto(live_server.url + "/")
    page.wait_for_selector("#p-pip_I")
    assert page.locator("#parameters input").count() == 21
    page.click("[data-preset=rest]")
    page.fill("#p-pip_I", "45")
    page.fill("#p-mcp_x_M", "30")
    page.click("#submit")
    page.wait_for_selector("#joints tbody tr")
    assert page.text_content("#status").startswith("HTTP 200")
    expected = model.forward({"pip_I": 45, "mcp_x_M": 30}).joints
    row = page.locator('#joints tr[data-joint="I_tip"] td')
    shown = [float(row.nth(k).text_content()) for k in (1, 2, 3)]
    assert shown == pytest.approx(expected["I_tip"], abs=0.006)  # two decimals on the page
    assert page.locator("#view-front line").count() == 19  # 5 palm rays + 14 phalanges
    assert "pip_I" in page.text_content("#curl")
    assert not page.outside_requests


def test_form_shows_the_services_error_and_clamps(page, live_server):
    page.goto(live_server.url + "/")
    page.wait_for_selector("#p-pip_I")
    page.click("#submit")
    page.wait_for_selector("#joints tbody tr")
    page.click("[data-preset=bad]")
    page.click("#submit")
    page.wait_for_selector("#error:not([hidden])")
    assert "HTTP 422" in page.text_content("#status")
    text = page.text_content("#error")
    assert "pip_I" in text and "200" in text and "[0, 120]" in text
    assert page.is_hidden("#result")  # the joints of the previous pose are not left standing
    page.check("#clamp")
    page.click("#submit")
    page.wait_for_function("document.querySelector('#status').textContent.includes('clamped')")
    assert "clamped: pip_I" in page.text_content("#status")
    assert page.is_hidden("#error")


def test_docs_render_offline(page, live_server):
    page.goto(live_server.url + "/docs")
    page.wait_for_selector(".opblock-summary-path", timeout=20000)
    paths = page.locator(".opblock-summary-path").all_text_contents()
    assert {"/fk", "/fk/batch", "/mesh", "/model", "/health"} <= {p.strip() for p in paths}
    assert not page.outside_requests


def test_the_models_presets_are_buttons(page, live_server, model):
    from handviz.model.presets import PRESETS, preset_theta

    page.goto(live_server.url + "/")
    page.wait_for_selector("[data-preset=fist]")
    shown = page.locator(".presets button").all_text_contents()
    assert shown == ["rest", *PRESETS, "out of range"]
    page.click("[data-preset=fist]")
    assert float(page.input_value("#p-pip_M")) == PRESETS["fist"]["pip_M"]
    page.click("#submit")
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('HTTP 200')")
    expected = model.forward(preset_theta("fist")).joints
    row = page.locator('#joints tr[data-joint="M_tip"] td')
    assert [float(row.nth(k).text_content()) for k in (1, 2, 3)] == pytest.approx(
        expected["M_tip"], abs=0.006
    )
    assert not page.outside_requests
