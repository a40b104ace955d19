"""The check that an error is one line (no traceback) naming what the test expects, for
the API (an exception's text) and the command line (exit 2, one stderr line); shared by
tests/test_input_ranges.py and tests/test_input_rules.py."""

from jaxvcs.cli import main


def one_line(text, *parts):
    text = str(text)
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    assert "Traceback" not in text
    for p in parts:
        assert p in lines[0], (p, lines[0])


def cli_error(capsys, argv, *parts):
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    one_line(err, *parts)
    return err
