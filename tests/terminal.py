"""What a person reads in a terminal: every line of a command's output within 100 columns."""

COLUMNS = 100


def assert_within_columns(text: str, *paths) -> None:
    """Each line of ``text`` fits in 100 columns once the given paths (temporary folders,
    sockets: as long as the machine makes them) are counted as one column each."""
    for line in text.splitlines():
        shown = line
        for path in sorted((str(p) for p in paths), key=len, reverse=True):
            shown = shown.replace(path, "P")
        assert len(shown) <= COLUMNS, f"{len(shown)} columns: {line!r}"
