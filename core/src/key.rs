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
        if self.0 >> INDEX_BITS == AUXILIARY {
            write!(f, "#{}", self.index())
        } else {
            write!(f, "{}{}", self.symbol(), self.index())
        }
    }
}

/// The symbol byte of allocated keys: not ASCII, so [`Key::new`] (which replaces non-ASCII
/// symbols by `?`) can never make one.
const AUXILIARY: u64 = 0x80;

/// Hands out ranges of keys for auxiliary variables, each disjoint from the others and from
/// every key [`Key::new`] makes ([`Problem::allocate_keys`](crate::Problem::allocate_keys)
/// owns one per problem). Allocated keys print as `#index`.
///
/// ```
/// use sextant_core::{Key, KeyAllocator};
/// let mut keys = KeyAllocator::default();
/// let switches = keys.range(3);
/// let covariances = keys.range(2);
/// assert_ne!(switches.key(2), covariances.key(0));
/// assert_eq!(covariances.position(covariances.key(1)), Some(1));
/// assert_eq!(switches.position(Key::new('s', 0)), None);
/// ```
#[derive(Clone, Debug, Default)]
pub struct KeyAllocator {
    next: u64,
}

impl KeyAllocator {
    /// The next `len` keys.
    pub fn range(&mut self, len: u64) -> KeyRange {
        let start = self.next;
        // 2⁵⁶ keys are more than any problem holds; saturate rather than wrap into a range
        // already given out.
        self.next = self.next.saturating_add(len).min(INDEX_MASK);
        KeyRange {
            start,
            len: self.next - start,
        }
    }
}

/// A range of allocated keys ([`KeyAllocator::range`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KeyRange {
    start: u64,
    len: u64,
}

impl KeyRange {
    /// The number of keys.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether the range is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The `i`-th key.
    ///
    /// # Panics
    /// If `i` is not below [`len`](Self::len): the caller asked for fewer keys.
    pub fn key(&self, i: u64) -> Key {
        assert!(i < self.len, "key {i} of a range of {}", self.len);
        Key((AUXILIARY << INDEX_BITS) | (self.start + i))
    }

    /// The position of `key` in the range, `None` when it is not in it.
    pub fn position(&self, key: Key) -> Option<u64> {
        let i = (key.0 >> INDEX_BITS == AUXILIARY).then(|| key.index().wrapping_sub(self.start))?;
        (i < self.len).then_some(i)
    }

    /// The keys in order.
    pub fn iter(&self) -> impl Iterator<Item = Key> + '_ {
        (0..self.len).map(|i| self.key(i))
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
    fn allocated_keys_never_collide() {
        let mut keys = KeyAllocator::default();
        let a = keys.range(1000);
        let b = keys.range(1000);
        let empty = keys.range(0);
        assert!(empty.is_empty());
        for i in 0..1000 {
            assert_eq!(b.position(a.key(i)), None);
            assert_eq!(a.position(b.key(i)), None);
            assert_eq!(a.position(a.key(i)), Some(i));
        }
        // No symbol Key::new accepts, ASCII or not, reaches the allocated space.
        for c in (0u8..=255).map(char::from).chain(['é', '∂', '🦀']) {
            for i in [0, 1, 999, 1000, 1999, INDEX_MASK] {
                let k = Key::new(c, i);
                assert_eq!(a.position(k), None, "{c:?} {i}");
                assert_eq!(b.position(k), None, "{c:?} {i}");
            }
        }
        assert_eq!(a.key(7).to_string(), "#7");
        assert_eq!(b.key(0).to_string(), "#1000");
    }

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
