//! [`BoundedVec`]: a list with a fixed capacity stored inline, so that decoding a message
//! never touches the heap.

use core::fmt;
use core::ops::{Deref, DerefMut};

use bincode::de::{BorrowDecoder, Decoder};
use bincode::enc::Encoder;
use bincode::error::{DecodeError, EncodeError};
use bincode::{BorrowDecode, Decode, Encode};
use serde::de::{SeqAccess, Visitor};
use serde::ser::SerializeSeq;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The reason bincode gives when a list on the wire is longer than its capacity; the datagram
/// decoder reports it as [`crate::DecodeError::Malformed`].
pub const OVER_CAPACITY: &str = "list longer than its capacity";

/// A list was asked to hold more than its capacity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a list of capacity {capacity} cannot hold {requested} items")]
pub struct CapacityError {
    /// The list's capacity.
    pub capacity: usize,
    /// How many items it would have held.
    pub requested: usize,
}

/// A list of at most `N` items of a `Copy` type, stored inline (no heap).
///
/// On the wire (bincode, and so in the datagram payload) it is exactly a `Vec<T>`: the length
/// as a varint `u64`, then the used items; decoding rejects a length over `N` before reading
/// any item. With serde it is a sequence (a JSON array).
///
/// It dereferences to the slice of used items, so `len()`, `iter()`, indexing and the other
/// slice methods work as on a `Vec`.
#[derive(Clone, Copy)]
pub struct BoundedVec<T: Copy + Default, const N: usize> {
    items: [T; N],
    len: usize,
}

impl<T: Copy + Default, const N: usize> BoundedVec<T, N> {
    /// The capacity, `N`.
    pub const CAPACITY: usize = N;

    /// An empty list.
    pub fn new() -> Self {
        Self {
            items: [T::default(); N],
            len: 0,
        }
    }

    /// A list holding a copy of `items`; fails when there are more than `N`.
    pub fn try_from_slice(items: &[T]) -> Result<Self, CapacityError> {
        let mut list = Self::new();
        let dest = list.items.get_mut(..items.len()).ok_or(CapacityError {
            capacity: N,
            requested: items.len(),
        })?;
        dest.copy_from_slice(items);
        list.len = items.len();
        Ok(list)
    }

    /// Appends `item`; fails, leaving the list unchanged, when it is full.
    pub fn push(&mut self, item: T) -> Result<(), CapacityError> {
        let slot = self.items.get_mut(self.len).ok_or(CapacityError {
            capacity: N,
            requested: self.len + 1,
        })?;
        *slot = item;
        self.len += 1;
        Ok(())
    }

    /// The used items.
    pub fn as_slice(&self) -> &[T] {
        &self.items[..self.len]
    }

    /// The used items, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.items[..self.len]
    }

    /// Number of used items.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no item is used.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether the list holds `N` items.
    pub fn is_full(&self) -> bool {
        self.len == N
    }

    /// The capacity, `N`.
    pub fn capacity(&self) -> usize {
        N
    }

    /// Removes every item (keeps the storage, which is inline anyway).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Iterator over the used items.
    pub fn iter(&self) -> core::slice::Iter<'_, T> {
        self.as_slice().iter()
    }
}

impl<T: Copy + Default, const N: usize> Default for BoundedVec<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy + Default, const N: usize> Deref for BoundedVec<T, N> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.as_slice()
    }
}

impl<T: Copy + Default, const N: usize> DerefMut for BoundedVec<T, N> {
    fn deref_mut(&mut self) -> &mut [T] {
        self.as_mut_slice()
    }
}

impl<T: Copy + Default, const N: usize> TryFrom<&[T]> for BoundedVec<T, N> {
    type Error = CapacityError;
    fn try_from(items: &[T]) -> Result<Self, CapacityError> {
        Self::try_from_slice(items)
    }
}

impl<'a, T: Copy + Default, const N: usize> IntoIterator for &'a BoundedVec<T, N> {
    type Item = &'a T;
    type IntoIter = core::slice::Iter<'a, T>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Equal when the used items are equal (unused storage is ignored).
impl<T: Copy + Default + PartialEq, const N: usize> PartialEq for BoundedVec<T, N> {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<T: Copy + Default + Eq, const N: usize> Eq for BoundedVec<T, N> {}

impl<T: Copy + Default + fmt::Debug, const N: usize> fmt::Debug for BoundedVec<T, N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<T: Copy + Default + Encode, const N: usize> Encode for BoundedVec<T, N> {
    fn encode<E: Encoder>(&self, encoder: &mut E) -> Result<(), EncodeError> {
        // The same layout as bincode's `Vec<T>`: length as u64, then the items.
        (self.len as u64).encode(encoder)?;
        for item in self.iter() {
            item.encode(encoder)?;
        }
        Ok(())
    }
}

/// Reads the length and checks it against `N` before any item is read.
fn decode_len<D: Decoder, T, const N: usize>(decoder: &mut D) -> Result<usize, DecodeError> {
    let len = u64::decode(decoder)?;
    if len > N as u64 {
        return Err(DecodeError::Other(OVER_CAPACITY));
    }
    // `len <= N`, so it fits a usize.
    let len = len as usize;
    // Account for the items against the configured limit, as bincode's `Vec<T>` does.
    decoder.claim_container_read::<T>(len)?;
    Ok(len)
}

impl<Context, T: Copy + Default + Decode<Context>, const N: usize> Decode<Context>
    for BoundedVec<T, N>
{
    fn decode<D: Decoder<Context = Context>>(decoder: &mut D) -> Result<Self, DecodeError> {
        let len = decode_len::<D, T, N>(decoder)?;
        let mut list = Self::new();
        for slot in &mut list.items[..len] {
            decoder.unclaim_bytes_read(core::mem::size_of::<T>());
            *slot = T::decode(decoder)?;
        }
        list.len = len;
        Ok(list)
    }
}

impl<'de, Context, T: Copy + Default + BorrowDecode<'de, Context>, const N: usize>
    BorrowDecode<'de, Context> for BoundedVec<T, N>
{
    fn borrow_decode<D: BorrowDecoder<'de, Context = Context>>(
        decoder: &mut D,
    ) -> Result<Self, DecodeError> {
        let len = decode_len::<D, T, N>(decoder)?;
        let mut list = Self::new();
        for slot in &mut list.items[..len] {
            decoder.unclaim_bytes_read(core::mem::size_of::<T>());
            *slot = T::borrow_decode(decoder)?;
        }
        list.len = len;
        Ok(list)
    }
}

impl<T: Copy + Default + Serialize, const N: usize> Serialize for BoundedVec<T, N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut seq = serializer.serialize_seq(Some(self.len))?;
        for item in self.iter() {
            seq.serialize_element(item)?;
        }
        seq.end()
    }
}

impl<'de, T: Copy + Default + Deserialize<'de>, const N: usize> Deserialize<'de>
    for BoundedVec<T, N>
{
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct ListVisitor<T, const N: usize>(core::marker::PhantomData<T>);

        impl<'de, T: Copy + Default + Deserialize<'de>, const N: usize> Visitor<'de> for ListVisitor<T, N> {
            type Value = BoundedVec<T, N>;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a sequence of at most {N} items")
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut list = BoundedVec::new();
                while let Some(item) = seq.next_element()? {
                    if list.push(item).is_err() {
                        return Err(serde::de::Error::invalid_length(N + 1, &self));
                    }
                }
                Ok(list)
            }
        }

        deserializer.deserialize_seq(ListVisitor::<T, N>(core::marker::PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type List = BoundedVec<u32, 3>;

    #[test]
    fn push_until_full_then_error_leaves_list_unchanged() {
        let mut l = List::new();
        assert!(l.is_empty());
        for i in 0..3 {
            l.push(i).unwrap();
        }
        assert!(l.is_full());
        assert_eq!(
            l.push(9),
            Err(CapacityError {
                capacity: 3,
                requested: 4
            })
        );
        assert_eq!(l.as_slice(), &[0, 1, 2]);
        l.clear();
        assert_eq!(l.len(), 0);
    }

    #[test]
    fn try_from_slice_checks_capacity() {
        assert_eq!(List::try_from_slice(&[1, 2]).unwrap().as_slice(), &[1, 2]);
        assert_eq!(
            List::try_from(&[1, 2, 3, 4][..]),
            Err(CapacityError {
                capacity: 3,
                requested: 4
            })
        );
    }

    #[test]
    fn equality_ignores_unused_storage() {
        let mut a = List::try_from_slice(&[1, 2, 3]).unwrap();
        a.clear();
        a.push(7).unwrap();
        let b = List::try_from_slice(&[7]).unwrap();
        assert_eq!(a, b);
        assert_eq!(format!("{a:?}"), "[7]");
    }

    #[test]
    fn bincode_layout_is_that_of_a_vec() {
        let cfg = bincode::config::standard();
        let l = List::try_from_slice(&[1, 300, 70000]).unwrap();
        let ours = bincode::encode_to_vec(l, cfg).unwrap();
        let vec = bincode::encode_to_vec(vec![1u32, 300, 70000], cfg).unwrap();
        assert_eq!(ours, vec);
        let (back, used): (List, usize) = bincode::decode_from_slice(&ours, cfg).unwrap();
        assert_eq!((back, used), (l, ours.len()));
    }

    #[test]
    fn bincode_decode_rejects_length_over_capacity() {
        let cfg = bincode::config::standard();
        let bytes = bincode::encode_to_vec(vec![1u32, 2, 3, 4], cfg).unwrap();
        let r: Result<(List, usize), _> = bincode::decode_from_slice(&bytes, cfg);
        assert!(matches!(r, Err(DecodeError::Other(OVER_CAPACITY))), "{r:?}");
    }

    #[test]
    fn serde_is_a_sequence_with_capacity_check() {
        let l = List::try_from_slice(&[4, 5]).unwrap();
        assert_eq!(serde_json::to_string(&l).unwrap(), "[4,5]");
        let back: List = serde_json::from_str("[4,5]").unwrap();
        assert_eq!(back, l);
        assert!(serde_json::from_str::<List>("[1,2,3,4]").is_err());
    }
}
