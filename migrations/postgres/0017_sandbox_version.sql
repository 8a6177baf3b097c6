-- Which sandbox timed an evaluation (issue 22), as migrations/0017 for SQLite. Never edit once landed.
ALTER TABLE evaluations ADD COLUMN sandbox_version TEXT;
