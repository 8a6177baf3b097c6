-- Upload notices (issue 19). Never edit once landed.
--
-- What the upload's checks noticed and let through (archive litter ignored,
-- posteriors written with few digits, a folder read as the top level), as a
-- JSON array of strings; NULL when there was nothing to say. The API answers
-- them in the 202; the web form's upload lands on the submission's page,
-- which shows them to the owner.
ALTER TABLE submissions ADD COLUMN notices TEXT;
