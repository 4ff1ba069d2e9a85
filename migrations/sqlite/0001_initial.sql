-- The service's schema: accounts and their API keys, and everything an
-- account owns. Documents are stored as the JSON the API speaks.

CREATE TABLE accounts (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL,
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- Only the SHA-256 of a key is kept; the key itself is shown once.
CREATE TABLE api_keys (
    id          INTEGER PRIMARY KEY,
    account_id  INTEGER NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    name        TEXT NOT NULL,
    key_sha256  TEXT NOT NULL UNIQUE,
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE riders (
    id          TEXT PRIMARY KEY,
    account_id  INTEGER NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    name        TEXT NOT NULL,
    -- The rider member of the request document (SPEC §7).
    rider_json  TEXT NOT NULL,
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX riders_by_account ON riders(account_id, created_at);

CREATE TABLE courses (
    id           TEXT PRIMARY KEY,
    account_id   INTEGER NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    name         TEXT NOT NULL,
    -- Where it came from: json, gpx, tcx or fit.
    source       TEXT NOT NULL,
    -- The course member of the request document; uploaded files are kept
    -- as the track points read from them.
    course_json  TEXT NOT NULL,
    summary_json TEXT NOT NULL,
    created_at   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX courses_by_account ON courses(account_id, created_at);

CREATE TABLE plans (
    id            TEXT PRIMARY KEY,
    account_id    INTEGER NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    -- The request with stored riders and courses filled in.
    request_json  TEXT NOT NULL,
    plan_json     TEXT NOT NULL,
    created_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX plans_by_account ON plans(account_id, created_at);

CREATE TABLE batches (
    id          TEXT PRIMARY KEY,
    account_id  INTEGER NOT NULL REFERENCES accounts(id) ON DELETE CASCADE,
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- One plan request of a batch: pending until its plan (or its error) is
-- stored, in the same transaction that marks it done.
CREATE TABLE batch_items (
    batch_id      TEXT NOT NULL REFERENCES batches(id) ON DELETE CASCADE,
    position      INTEGER NOT NULL,
    request_json  TEXT NOT NULL,
    status        TEXT NOT NULL DEFAULT 'pending' CHECK (status IN ('pending', 'done', 'failed')),
    plan_id       TEXT REFERENCES plans(id),
    error_json    TEXT,
    PRIMARY KEY (batch_id, position)
);
CREATE INDEX batch_items_pending ON batch_items(status, batch_id, position);
