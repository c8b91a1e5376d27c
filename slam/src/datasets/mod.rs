//! Adapters for published data sets in their own formats: each reads a data set's files as
//! their authors wrote them, checking them as [`crate::io`]'s readers do (every problem a
//! [`FileError`](crate::io::FileError) naming the file, line and field), and converts them to
//! sextant's structs: libRSF's files ([`librsf`]) and the real-robot calibration recordings
//! ([`real`]). The methods they feed (robust back-ends, calibration) live elsewhere.

pub mod librsf;
pub mod real;
