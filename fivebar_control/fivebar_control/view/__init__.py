"""`fivebar view`: a cell bag as one self-contained HTML page (see :mod:`.page`)."""
