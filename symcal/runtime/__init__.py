"""Numeric code that runs inside the modules symcal emits (embedded verbatim) and, where shared, inside symcal.

Every module here depends on numpy alone: ``symcal emit`` copies its text below the embedding
marker line (:func:`symcal.emit.module.runtime_body`) into a standalone file.  Above the marker,
a module imports only from its siblings and from :mod:`symcal.runtime.generated` (placeholders for
the names a generated module binds itself), so that each one imports, lints and reads on its own.
"""
