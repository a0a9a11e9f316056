"""The optional stacks of torchrl-sds: an import that fails names the extra that installs it."""

from __future__ import annotations


def missing_extra(module: str, extra: str, error: ImportError) -> ImportError:
    """The ``ImportError`` to raise from ``error`` when ``module`` lacks what ``extra`` installs.

    Examples:
        >>> try:
        ...     import not_a_module_anywhere
        ... except ImportError as error:
        ...     print(missing_extra("a_module", "mazes", error))
        a_module needs not_a_module_anywhere, which the 'mazes' extra installs:
        pip install 'torchrl-sds[mazes]'
    """
    return ImportError(
        f"{module} needs {error.name}, which the {extra!r} extra installs: pip install 'torchrl-sds[{extra}]'"
    )
