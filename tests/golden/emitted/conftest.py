# The emitted goldens are data compared byte for byte (tests/emit/test_emitted_golden.py), not test modules.
collect_ignore_glob = ["*.py"]
