"""Maintainer tools: the measurements behind figures quoted in the docs, run as ``python -m tools.<name>``.

They are not part of the installed package; ``tools/README.md``
says what each one measures and how to run it.
"""
