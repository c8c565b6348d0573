-- Raw emission models (thesis 5.8, 5.13): base maps of a qss job plus NOx / PM correction
-- formulas of sr jobs, frozen into one spec that predicts for any dataset with the columns.
CREATE TABLE models (
    id           TEXT PRIMARY KEY,
    name         TEXT NOT NULL,
    spec_json    TEXT NOT NULL,
    sources_json TEXT NOT NULL,
    created_at   TEXT NOT NULL
);
