-- Recorded rides: the file as it was uploaded (read again for calibrations
-- and predictions) and the summary read from it.
CREATE TABLE rides (
    id           TEXT PRIMARY KEY,
    account_id   INTEGER NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    name         TEXT NOT NULL,
    -- The file's format: gpx, tcx or fit.
    source       TEXT NOT NULL,
    file         BLOB NOT NULL,
    summary_json TEXT NOT NULL,
    created_at   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX rides_by_account ON rides(account_id, created_at);
