-- Batch items as a shared queue (as migrations/sqlite/0004_leases.sql):
-- the replica working an item holds a lease on it (its id and the lease's
-- end, in ms since 1970 by the database's clock), renewed while it plans;
-- an item whose lease has run out (its replica died) is taken by the next
-- replica that looks, with SELECT … FOR UPDATE SKIP LOCKED.
ALTER TABLE batch_items ADD COLUMN claimed_by TEXT;
ALTER TABLE batch_items ADD COLUMN lease_expires_ms BIGINT;
