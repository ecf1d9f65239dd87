"""Test tooling shared by the tests and the benchmarks (not part of the installed package):
headless Chromium through Playwright, and a protocol-level viser client."""
