"""Command-line interface (placeholder, filled in by the foundation issue)."""


def main(argv=None) -> int:
    return 0
