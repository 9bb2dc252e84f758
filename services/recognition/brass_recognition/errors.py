"""The errors of the recognition library.

    ValueError
    ├── RecognitionInputError   (a scene cloud the detector cannot use; names the input)
    └── ModelLibraryError       (an empty, incomplete or corrupt model dataset; names the file)

The service maps both to ``brass.ValidationError`` (422), so through the gateway a caller
sees which input or which file of the mapped dataset was wrong.
"""

from __future__ import annotations


class RecognitionInputError(ValueError):
    """A scene or training view the recognizer cannot use, with what was expected."""


class ModelLibraryError(ValueError):
    """An object model dataset that is empty, incomplete or corrupt; names the file."""
