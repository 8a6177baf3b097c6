-- Which sandbox timed an evaluation (issue 22). Never edit once landed.
--
-- Times measured by the sandbox (timed_by = 'sandbox': code submissions and
-- the WASI reference row) depend on how the sandbox runs modules, and times
-- of two sandbox versions are not comparable, so /admin flags a suite that
-- holds any of another version than the server's. NULL: not timed by the
-- sandbox, or timed before the version was kept (version 1: every run in the
-- worker's process with epoch checks).
ALTER TABLE evaluations ADD COLUMN sandbox_version TEXT;
