-- Bearer tokens (server/src/auth.rs): only the SHA-256 of each secret is kept. A worker
-- belongs to the token that registered it, and a sweep records the token that created it.

CREATE TABLE tokens (
    id            INTEGER PRIMARY KEY,
    name          TEXT    NOT NULL UNIQUE,
    role          TEXT    NOT NULL CHECK (role IN ('read', 'submit', 'worker')),
    hash          TEXT    NOT NULL UNIQUE,
    created_at_ms INTEGER NOT NULL,
    revoked_at_ms INTEGER
);

ALTER TABLE workers ADD COLUMN token_name TEXT;
ALTER TABLE sweeps ADD COLUMN created_by TEXT;
