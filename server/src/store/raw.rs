//! A fast row reader for bulk scans (the time-series export, the statistics fold).
//!
//! sqlx copies every value of every row it returns (`sqlite3_value_dup`, one allocation
//! per column) and hands rows across threads: about 0.25 µs per column, so a
//! 1,000,000-row time series of 24 columns spends 6 s in decoding alone. This reader
//! steps a prepared statement on the connection's own SQLite handle — locked out from
//! sqlx's worker thread by [`LockedSqliteHandle`] for as long as the scan runs — and
//! reads each column in place (`sqlite3_column_int64` / `_double`), allocation-free.
//!
//! It is synchronous: call it from `spawn_blocking`, never on an async worker thread.
//! Everything unsafe in the server is in this file: a statement is prepared on a live,
//! locked handle, read only between `SQLITE_ROW` and the next step, and finalized on
//! drop before the lock is released (the borrow of the handle guarantees the order).

use libsqlite3_sys as ffi;
use sqlx::sqlite::LockedSqliteHandle;
use std::ffi::{CStr, c_int};
use std::marker::PhantomData;
use std::ptr::NonNull;

/// A prepared statement on a locked connection.
pub struct RawQuery<'h> {
    db: NonNull<ffi::sqlite3>,
    stmt: NonNull<ffi::sqlite3_stmt>,
    /// The statement must not outlive the lock on the handle.
    _handle: PhantomData<&'h mut ()>,
}

/// The current row of a [`RawQuery`].
pub struct RawRow<'q> {
    stmt: NonNull<ffi::sqlite3_stmt>,
    _query: PhantomData<&'q ()>,
}

fn error(db: NonNull<ffi::sqlite3>, code: c_int, what: &str) -> sqlx::Error {
    // SAFETY: `db` is a live handle; sqlite3_errmsg returns a NUL-terminated string
    // owned by SQLite, copied here before any other call on the handle.
    let msg = unsafe { CStr::from_ptr(ffi::sqlite3_errmsg(db.as_ptr())) }
        .to_string_lossy()
        .into_owned();
    sqlx::Error::Protocol(format!("{what}: SQLite error {code}: {msg}"))
}

impl<'h> RawQuery<'h> {
    /// Prepares `sql` on the locked connection.
    pub fn prepare(handle: &'h mut LockedSqliteHandle<'_>, sql: &CStr) -> sqlx::Result<Self> {
        let db = handle.as_raw_handle();
        let mut stmt = std::ptr::null_mut();
        // SAFETY: `db` is live and locked for 'h; `sql` is NUL-terminated (-1 length);
        // `stmt` receives a statement we own and finalize in Drop.
        let rc = unsafe {
            ffi::sqlite3_prepare_v2(
                db.as_ptr(),
                sql.as_ptr(),
                -1,
                &mut stmt,
                std::ptr::null_mut(),
            )
        };
        if rc != ffi::SQLITE_OK {
            return Err(error(db, rc, "prepare"));
        }
        let stmt = NonNull::new(stmt)
            .ok_or_else(|| sqlx::Error::Protocol("prepare: empty statement".into()))?;
        Ok(Self {
            db,
            stmt,
            _handle: PhantomData,
        })
    }

    /// Binds parameter `index` (1-based) to `value`.
    pub fn bind_i64(&mut self, index: c_int, value: i64) -> sqlx::Result<()> {
        // SAFETY: the statement is live and not being stepped.
        let rc = unsafe { ffi::sqlite3_bind_int64(self.stmt.as_ptr(), index, value) };
        if rc != ffi::SQLITE_OK {
            return Err(error(self.db, rc, "bind"));
        }
        Ok(())
    }

    /// Steps to the next row; `None` when done.
    pub fn next_row(&mut self) -> sqlx::Result<Option<RawRow<'_>>> {
        // SAFETY: the statement is live; the returned row borrows `self`, so it cannot
        // be read after the next step.
        let rc = unsafe { ffi::sqlite3_step(self.stmt.as_ptr()) };
        match rc {
            ffi::SQLITE_ROW => Ok(Some(RawRow {
                stmt: self.stmt,
                _query: PhantomData,
            })),
            ffi::SQLITE_DONE => Ok(None),
            _ => Err(error(self.db, rc, "step")),
        }
    }
}

impl Drop for RawQuery<'_> {
    fn drop(&mut self) {
        // SAFETY: finalized exactly once, while the handle is still locked.
        unsafe {
            ffi::sqlite3_finalize(self.stmt.as_ptr());
        }
    }
}

impl RawRow<'_> {
    /// Column `i` (0-based) as an integer.
    pub fn i64(&self, i: c_int) -> i64 {
        // SAFETY: the statement is on a row (SQLITE_ROW) for the life of `self`; an
        // out-of-range column reads as 0 (SQLite's contract).
        unsafe { ffi::sqlite3_column_int64(self.stmt.as_ptr(), i) }
    }

    /// Column `i` (0-based) as a float.
    pub fn f64(&self, i: c_int) -> f64 {
        // SAFETY: as for `i64`.
        unsafe { ffi::sqlite3_column_double(self.stmt.as_ptr(), i) }
    }
}
