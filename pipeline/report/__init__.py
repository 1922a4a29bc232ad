"""The HTML report: sections of text, tables and embedded figures, built from stage outputs."""
