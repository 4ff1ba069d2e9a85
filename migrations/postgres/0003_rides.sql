-- Recorded rides: the file as it was uploaded (read again for calibrations
-- and predictions) and the summary read from it.
CREATE TABLE rides (
    id           TEXT COLLATE "C" PRIMARY KEY,
    account_id   BIGINT NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    name         TEXT NOT NULL,
    -- The file's format: gpx, tcx or fit.
    source       TEXT NOT NULL,
    file         BYTEA NOT NULL,
    summary_json TEXT NOT NULL,
    created_at   TEXT COLLATE "C" NOT NULL DEFAULT velopace_now()
);
CREATE INDEX rides_by_account ON rides(account_id, created_at);
