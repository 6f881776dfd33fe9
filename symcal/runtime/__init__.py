"""Numeric code that runs both inside symcal and, embedded verbatim, inside the modules symcal emits.

Every module here depends on numpy alone and imports nothing of symcal, so that
``symcal emit`` can copy its text into a standalone file.
"""
