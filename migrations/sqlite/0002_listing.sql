-- What lists and filters need without opening every document: a plan's
-- rider and course (when it named stored ones), strategy, predicted time
-- and summary; a rider's default limits; cancelled batch items.

ALTER TABLE plans ADD COLUMN rider_id TEXT;
ALTER TABLE plans ADD COLUMN course_id TEXT;
ALTER TABLE plans ADD COLUMN strategy TEXT;
ALTER TABLE plans ADD COLUMN predicted_time_s REAL;
ALTER TABLE plans ADD COLUMN summary_json TEXT;
UPDATE plans SET
    strategy = json_extract(plan_json, '$.strategy'),
    predicted_time_s = json_extract(plan_json, '$.predicted_time_s'),
    summary_json = json_extract(plan_json, '$.summary');
CREATE INDEX plans_by_rider ON plans(account_id, rider_id, created_at);
CREATE INDEX plans_by_course ON plans(account_id, course_id, created_at);

-- The limits member of the request document, used when a plan names the
-- rider and gives no limit of its own.
ALTER TABLE riders ADD COLUMN limits_json TEXT;

-- SQLite cannot change a CHECK or a foreign key in place: the items table
-- is rebuilt with 'cancelled' as a status, plans that may be deleted, and
-- the ids its request named.
CREATE TABLE batch_items_new (
    batch_id      TEXT NOT NULL REFERENCES batches(id) ON DELETE CASCADE,
    position      INTEGER NOT NULL,
    request_json  TEXT NOT NULL,
    status        TEXT NOT NULL DEFAULT 'pending' CHECK (status IN ('pending', 'done', 'failed', 'cancelled')),
    -- A deleted plan leaves its item done, without the plan.
    plan_id       TEXT REFERENCES plans(id) ON DELETE SET NULL,
    error_json    TEXT,
    -- The stored rider and course the request named, if any.
    rider_id      TEXT,
    course_id     TEXT,
    PRIMARY KEY (batch_id, position)
);
INSERT INTO batch_items_new (batch_id, position, request_json, status, plan_id, error_json)
    SELECT batch_id, position, request_json, status, plan_id, error_json FROM batch_items;
DROP TABLE batch_items;
ALTER TABLE batch_items_new RENAME TO batch_items;
CREATE INDEX batch_items_pending ON batch_items(status, batch_id, position);
CREATE INDEX batches_by_account ON batches(account_id, created_at);
