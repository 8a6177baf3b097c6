-- Upload notices, as migrations/0013 for SQLite.
ALTER TABLE submissions ADD COLUMN notices TEXT;
