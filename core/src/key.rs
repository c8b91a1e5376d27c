//! Keys: cheap, readable names of variables, a symbol and an index (`x3`, `l7`).

use core::fmt;

/// The name of a variable: a symbol character and an index, packed in one `u64`
/// (8 bits of ASCII symbol, 56 bits of index), so it hashes and compares as an integer.
///
/// ```
/// use sextant_core::Key;
/// use sextant_core::symbols::X;
/// assert_eq!(X(3), Key::new('x', 3));
/// assert_eq!(X(3).to_string(), "x3");
/// ```
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Key(u64);

const INDEX_BITS: u32 = 56;
const INDEX_MASK: u64 = (1 << INDEX_BITS) - 1;

impl Key {
    /// The key of symbol `symbol` (ASCII; others are replaced by `?`) and `index`
    /// (its low 56 bits).
    pub const fn new(symbol: char, index: u64) -> Self {
        let s = if symbol.is_ascii() {
            symbol as u64
        } else {
            b'?' as u64
        };
        Key((s << INDEX_BITS) | (index & INDEX_MASK))
    }

    /// The symbol character.
    pub const fn symbol(self) -> char {
        (self.0 >> INDEX_BITS) as u8 as char
    }

    /// The index.
    pub const fn index(self) -> u64 {
        self.0 & INDEX_MASK
    }

    /// The packed representation.
    pub const fn raw(self) -> u64 {
        self.0
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.symbol(), self.index())
    }
}

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// Shorthands in the style of GTSAM's `symbol_shorthand`: `X(3)` is `Key::new('x', 3)`.
#[allow(non_snake_case)]
pub mod symbols {
    use super::Key;

    macro_rules! shorthand {
        ($($name:ident $c:literal $what:literal),* $(,)?) => {$(
            #[doc = concat!("The key `", $c, "i`: ", $what, ".")]
            pub const fn $name(i: u64) -> Key {
                Key::new($c, i)
            }
        )*};
    }

    shorthand! {
        X 'x' "a pose",
        L 'l' "a landmark",
        P 'p' "a point",
        V 'v' "a velocity",
        B 'b' "a bias",
        C 'c' "a calibration parameter",
        S 's' "a switch variable",
        W 'w' "a covariance (weight) variable",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_round_trips() {
        let k = Key::new('l', 123_456_789);
        assert_eq!((k.symbol(), k.index()), ('l', 123_456_789));
        assert_eq!(format!("{k:?}"), "l123456789");
        assert_eq!(Key::new('é', 1).symbol(), '?');
        assert!(Key::new('a', 5) < Key::new('b', 0));
        assert_eq!(Key::new('x', INDEX_MASK + 3).index(), 2);
    }
}
