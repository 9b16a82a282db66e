"""The live page's static files (HTML, JS, CSS), shipped as package data; served by daemon/live.py."""
