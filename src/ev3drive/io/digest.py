"""The digest a results file carries of its own inputs and numbers.

A results file (the workshop's ``results.json``, ``grade.json``) holds a ``digest`` entry:
the SHA-256 of every other entry, encoded canonically (:func:`ev3drive.encoding.dumps`, keys
sorted). A file edited by hand (a gain changed, a verdict flipped) no longer matches, and
``ev3drive report --from`` and ``ev3drive check`` say so.

This detects editing, not a determined forger: the digest is not a signature, and anyone who
edits the file and recomputes the digest with this module gets a file that matches. ``ev3drive
check`` goes further and reruns what the file claims.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ev3drive.encoding import dumps, jsonable
from ev3drive.errors import Ev3DriveError

__all__ = ["DIGEST_KEY", "DIGEST_NOTE", "results_digest", "stamp_digest",
           "verify_results_digest"]

#: The entry of a results file that holds its digest.
DIGEST_KEY = "digest"
#: What the digest can and cannot tell, said wherever it is checked.
DIGEST_NOTE = ("the digest detects editing, not a determined forger (anyone can recompute "
               "it); `ev3drive check` reruns what the file claims")


def results_digest(doc: Mapping[str, Any]) -> str:
    """``sha256:`` and the hex digest of every entry of ``doc`` but the digest itself."""
    body = {k: v for k, v in doc.items() if k != DIGEST_KEY}
    # through the JSON text, so a document read back from its file digests as it was written
    text = dumps(json.loads(dumps(jsonable(body))))
    return "sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()


def stamp_digest(doc: Mapping[str, Any]) -> dict[str, Any]:
    """``doc`` with its digest entry (``{"sha256": ..., "covers": ..., "note": ...}``)."""
    out = {k: v for k, v in doc.items() if k != DIGEST_KEY}
    out[DIGEST_KEY] = {"sha256": results_digest(out),
                       "covers": "every entry of this file but this one, keys sorted",
                       "note": DIGEST_NOTE}
    return out


def verify_results_digest(doc: Mapping[str, Any], where: str | Path) -> None:
    """Refuse a results document whose digest is missing or does not match its contents.

    Parameters
    ----------
    doc : mapping
        The document as read from its file.
    where : str or Path
        How to name it in the message (``--from results.json``).

    Raises
    ------
    Ev3DriveError
        The digest is missing (written by an older ev3drive, or removed) or differs: the
        file was edited after it was written.
    """
    entry = doc.get(DIGEST_KEY)
    stated = entry.get("sha256") if isinstance(entry, Mapping) else None
    if not isinstance(stated, str):
        raise Ev3DriveError(f"{where}: carries no digest of its numbers (written by an older "
                            "ev3drive, or the digest was removed); rerun the command that "
                            f"wrote it. Note: {DIGEST_NOTE}")
    if stated != results_digest(doc):
        raise Ev3DriveError(f"{where}: its digest does not match its contents: the file was "
                            "edited after it was written; rerun the command that wrote it "
                            f"or run `ev3drive check {Path(str(where).split()[-1]).name}` to "
                            f"see which numbers do not reproduce. Note: {DIGEST_NOTE}")
