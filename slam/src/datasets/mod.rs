//! Adapters for published data sets in their own formats: each reads a data set's files as
//! their authors wrote them into plain structs, checking them as [`crate::io`]'s readers do
//! (every problem a [`FileError`](crate::io::FileError) naming the file, line and field). They
//! interpret nothing: turning the records into a problem is the caller's job.

pub mod librsf;
