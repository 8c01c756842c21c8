"""The browser fixtures, for every dashboard test module that drives chromium."""

from tests.dashboard.test_browser import browser, walking_server  # noqa: F401 - fixtures, found by name
