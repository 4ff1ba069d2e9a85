-- What lists and filters need without opening every document (as
-- migrations/sqlite/0002_listing.sql): a plan's rider and course,
-- strategy, predicted time and summary; a rider's default limits;
-- cancelled batch items. The service fills the plan columns as it stores
-- a plan, so there is nothing to fill in here.

ALTER TABLE plans ADD COLUMN rider_id TEXT COLLATE "C";
ALTER TABLE plans ADD COLUMN course_id TEXT COLLATE "C";
ALTER TABLE plans ADD COLUMN strategy TEXT;
ALTER TABLE plans ADD COLUMN predicted_time_s DOUBLE PRECISION;
ALTER TABLE plans ADD COLUMN summary_json TEXT;
CREATE INDEX plans_by_rider ON plans(account_id, rider_id, created_at);
CREATE INDEX plans_by_course ON plans(account_id, course_id, created_at);

-- The limits member of the request document, used when a plan names the
-- rider and gives no limit of its own.
ALTER TABLE riders ADD COLUMN limits_json TEXT;

ALTER TABLE batch_items DROP CONSTRAINT batch_items_status_check;
ALTER TABLE batch_items ADD CONSTRAINT batch_items_status_check
    CHECK (status IN ('pending', 'done', 'failed', 'cancelled'));
-- A deleted plan leaves its item done, without the plan.
ALTER TABLE batch_items DROP CONSTRAINT batch_items_plan_id_fkey;
ALTER TABLE batch_items ADD CONSTRAINT batch_items_plan_id_fkey
    FOREIGN KEY (plan_id) REFERENCES plans(id) ON DELETE SET NULL;
-- The stored rider and course the request named, if any.
ALTER TABLE batch_items ADD COLUMN rider_id TEXT COLLATE "C";
ALTER TABLE batch_items ADD COLUMN course_id TEXT COLLATE "C";
CREATE INDEX batches_by_account ON batches(account_id, created_at);
