"""The scanner's exceptions, all raised with the file, view or input they are about.

    ScannerError
    ├── ScanInputError         bad argument (names the input and what was expected)
    ├── DeviceError            a driver refused or failed (names the device)
    ├── LayoutError            a dataset file is missing or corrupt (names the file)
    │   └── MissingViewError   a view named by the scan is absent
    ├── ChessboardNotFoundError  the board could not be detected in a view
    └── PartialScanError       writing would overwrite an existing (partial) scan
"""

from __future__ import annotations


class ScannerError(Exception):
    """Base of every error the scanner raises on purpose."""


class ScanInputError(ScannerError, ValueError):
    """An argument is out of range or of the wrong kind."""


class DeviceError(ScannerError):
    """A device driver failed or was used in a way it does not allow."""


class LayoutError(ScannerError):
    """A file of the BigBIRD/YCB layout is missing, unreadable or malformed."""


class MissingViewError(LayoutError):
    """A view the scan should contain is missing."""


class ChessboardNotFoundError(ScannerError):
    """The chessboard was not detected in a view."""


class PartialScanError(ScannerError):
    """An object's folder already holds (part of) a scan, which is never overwritten."""
