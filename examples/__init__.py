"""Runnable examples written against the public jaxvcs API (each is run by tests/test_examples.py)."""
