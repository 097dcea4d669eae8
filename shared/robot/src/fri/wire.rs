//! Protocol-buffer wire primitives, hand-written so that decoding works on borrowed slices and
//! encoding writes into a caller's fixed buffer: nothing here allocates.
//!
//! Only what FRI 1.15 uses is supported: varints, 64-bit fixed values (doubles) and
//! length-delimited fields (sub-messages and packed repeated scalars). 32-bit fixed values are
//! skipped when they appear in unknown fields; groups (wire types 3 and 4, deprecated since
//! proto2) are refused as malformed.

use super::FriError;

/// Wire type of a protobuf field, the low three bits of its tag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum WireType {
    Varint,
    Fixed64,
    LengthDelimited,
    Fixed32,
}

impl WireType {
    fn bits(self) -> u64 {
        match self {
            WireType::Varint => 0,
            WireType::Fixed64 => 1,
            WireType::LengthDelimited => 2,
            WireType::Fixed32 => 5,
        }
    }
}

/// A cursor over one (sub-)message's bytes.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// Name of the message being read, for error messages.
    context: &'static str,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8], context: &'static str) -> Self {
        Reader {
            bytes,
            pos: 0,
            context,
        }
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.pos >= self.bytes.len()
    }

    fn truncated(&self) -> FriError {
        FriError::Truncated {
            context: self.context,
        }
    }

    pub(crate) fn malformed(&self, reason: &'static str) -> FriError {
        FriError::Malformed {
            context: self.context,
            reason,
        }
    }

    /// Reads a base-128 varint of at most 10 bytes.
    pub(crate) fn varint(&mut self) -> Result<u64, FriError> {
        let mut value = 0u64;
        for index in 0..10 {
            let byte = *self.bytes.get(self.pos).ok_or_else(|| self.truncated())?;
            self.pos += 1;
            // The tenth byte may only carry the single remaining bit of a u64.
            if index == 9 && byte > 1 {
                return Err(self.malformed("varint longer than 64 bits"));
            }
            value |= u64::from(byte & 0x7f) << (7 * index);
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(self.malformed("varint longer than 10 bytes"))
    }

    /// Reads a field tag; returns the field number and its wire type.
    pub(crate) fn tag(&mut self) -> Result<(u32, WireType), FriError> {
        let key = self.varint()?;
        let field = key >> 3;
        if field == 0 || field > u64::from(u32::MAX >> 3) {
            return Err(self.malformed("field number out of range"));
        }
        let wire_type = match key & 7 {
            0 => WireType::Varint,
            1 => WireType::Fixed64,
            2 => WireType::LengthDelimited,
            5 => WireType::Fixed32,
            _ => return Err(self.malformed("unsupported wire type (group or reserved)")),
        };
        Ok((field as u32, wire_type))
    }

    fn take(&mut self, count: usize) -> Result<&'a [u8], FriError> {
        let end = self
            .pos
            .checked_add(count)
            .filter(|&end| end <= self.bytes.len())
            .ok_or_else(|| self.truncated())?;
        let slice = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(slice)
    }

    pub(crate) fn fixed64(&mut self) -> Result<u64, FriError> {
        let bytes = self.take(8)?;
        let mut array = [0u8; 8];
        array.copy_from_slice(bytes);
        Ok(u64::from_le_bytes(array))
    }

    pub(crate) fn double(&mut self) -> Result<f64, FriError> {
        self.fixed64().map(f64::from_bits)
    }

    /// Reads the payload of a length-delimited field.
    pub(crate) fn length_delimited(&mut self) -> Result<&'a [u8], FriError> {
        let length = self.varint()?;
        let length = usize::try_from(length).map_err(|_| self.truncated())?;
        self.take(length)
    }

    /// Reads a `uint32` (varint that must fit 32 bits).
    pub(crate) fn uint32(&mut self) -> Result<u32, FriError> {
        let value = self.varint()?;
        u32::try_from(value).map_err(|_| self.malformed("uint32 value out of range"))
    }

    /// Reads an `int32` or enum: negative values arrive sign-extended to 64 bits.
    pub(crate) fn int32(&mut self) -> Result<i32, FriError> {
        let value = self.varint()? as i64;
        i32::try_from(value).map_err(|_| self.malformed("int32 value out of range"))
    }

    /// Skips the payload of a field this codec does not use.
    pub(crate) fn skip(&mut self, wire_type: WireType) -> Result<(), FriError> {
        match wire_type {
            WireType::Varint => self.varint().map(drop),
            WireType::Fixed64 => self.take(8).map(drop),
            WireType::LengthDelimited => self.length_delimited().map(drop),
            WireType::Fixed32 => self.take(4).map(drop),
        }
    }

    /// Checks that a known field arrived with the wire type its schema gives it.
    pub(crate) fn expect(&self, found: WireType, wanted: WireType) -> Result<(), FriError> {
        if found == wanted {
            Ok(())
        } else {
            Err(self.malformed("field has the wrong wire type"))
        }
    }
}

/// Writes protobuf fields into a fixed byte buffer.
pub(crate) struct Writer<'a> {
    buffer: &'a mut [u8],
    pos: usize,
}

/// Bytes reserved for the length prefix of a sub-message before its size is known. Every FRI
/// message fits in 1500 bytes, so its sub-messages are shorter than 2^14 and need at most 2.
const LENGTH_PREFIX_RESERVE: usize = 2;

impl<'a> Writer<'a> {
    pub(crate) fn new(buffer: &'a mut [u8]) -> Self {
        Writer { buffer, pos: 0 }
    }

    pub(crate) fn len(&self) -> usize {
        self.pos
    }

    fn byte(&mut self, byte: u8) -> Result<(), FriError> {
        let slot = self
            .buffer
            .get_mut(self.pos)
            .ok_or(FriError::BufferTooSmall)?;
        *slot = byte;
        self.pos += 1;
        Ok(())
    }

    fn raw_varint(&mut self, mut value: u64) -> Result<(), FriError> {
        while value >= 0x80 {
            self.byte((value as u8 & 0x7f) | 0x80)?;
            value >>= 7;
        }
        self.byte(value as u8)
    }

    fn tag(&mut self, field: u32, wire_type: WireType) -> Result<(), FriError> {
        self.raw_varint((u64::from(field) << 3) | wire_type.bits())
    }

    pub(crate) fn uint32(&mut self, field: u32, value: u32) -> Result<(), FriError> {
        self.tag(field, WireType::Varint)?;
        self.raw_varint(u64::from(value))
    }

    /// Writes an `int32` or enum value; negative values are sign-extended as protobuf requires.
    pub(crate) fn int32(&mut self, field: u32, value: i32) -> Result<(), FriError> {
        self.tag(field, WireType::Varint)?;
        self.raw_varint(i64::from(value) as u64)
    }

    pub(crate) fn double(&mut self, field: u32, value: f64) -> Result<(), FriError> {
        self.tag(field, WireType::Fixed64)?;
        for byte in value.to_bits().to_le_bytes() {
            self.byte(byte)?;
        }
        Ok(())
    }

    /// Writes a sub-message whose body `write_body` produces. The body is written after a
    /// reserved length prefix and moved down by one byte when its length fits a single byte, so
    /// no size pass and no scratch buffer are needed.
    pub(crate) fn message(
        &mut self,
        field: u32,
        write_body: impl FnOnce(&mut Writer<'_>) -> Result<(), FriError>,
    ) -> Result<(), FriError> {
        self.tag(field, WireType::LengthDelimited)?;
        let prefix_at = self.pos;
        let body_at = prefix_at + LENGTH_PREFIX_RESERVE;
        if body_at > self.buffer.len() {
            return Err(FriError::BufferTooSmall);
        }
        let mut body = Writer::new(&mut self.buffer[body_at..]);
        write_body(&mut body)?;
        let body_len = body.pos;
        if body_len >= 1 << 14 {
            return Err(FriError::BufferTooSmall);
        }
        if body_len < 0x80 {
            self.buffer[prefix_at] = body_len as u8;
            self.buffer
                .copy_within(body_at..body_at + body_len, prefix_at + 1);
            self.pos = prefix_at + 1 + body_len;
        } else {
            self.buffer[prefix_at] = (body_len as u8 & 0x7f) | 0x80;
            self.buffer[prefix_at + 1] = (body_len >> 7) as u8;
            self.pos = body_at + body_len;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varint_round_trip_covers_every_length() {
        for value in [
            0u64,
            1,
            127,
            128,
            300,
            16_383,
            16_384,
            u32::MAX as u64,
            u64::MAX,
        ] {
            let mut buffer = [0u8; 16];
            let mut writer = Writer::new(&mut buffer);
            writer.raw_varint(value).unwrap();
            let len = writer.len();
            let mut reader = Reader::new(&buffer[..len], "test");
            assert_eq!(reader.varint().unwrap(), value);
            assert!(reader.is_empty());
        }
    }

    #[test]
    fn overlong_varint_is_malformed() {
        let bytes = [0xffu8; 11];
        let mut reader = Reader::new(&bytes, "test");
        assert!(matches!(reader.varint(), Err(FriError::Malformed { .. })));
    }

    #[test]
    fn negative_int32_is_sign_extended_and_read_back() {
        let mut buffer = [0u8; 16];
        let mut writer = Writer::new(&mut buffer);
        writer.int32(1, -3).unwrap();
        // Tag byte plus a 10-byte varint.
        assert_eq!(writer.len(), 11);
        let mut reader = Reader::new(&buffer[..11], "test");
        assert_eq!(reader.tag().unwrap(), (1, WireType::Varint));
        assert_eq!(reader.int32().unwrap(), -3);
    }

    #[test]
    fn nested_message_uses_a_two_byte_prefix_only_when_needed() {
        let mut buffer = [0u8; 400];
        let mut writer = Writer::new(&mut buffer);
        writer
            .message(1, |body| {
                for _ in 0..20 {
                    body.double(1, 1.0)?;
                }
                Ok(())
            })
            .unwrap();
        // 20 * 9 = 180 bytes of body: tag + 2-byte length + body.
        assert_eq!(writer.len(), 183);
        let mut small = [0u8; 16];
        let mut writer = Writer::new(&mut small);
        writer.message(2, |body| body.uint32(1, 5)).unwrap();
        let len = writer.len();
        assert_eq!(&small[..len], &[0x12, 0x02, 0x08, 0x05]);
    }

    #[test]
    fn writing_past_the_buffer_is_an_error() {
        let mut buffer = [0u8; 4];
        let mut writer = Writer::new(&mut buffer);
        assert_eq!(writer.double(1, 0.0), Err(FriError::BufferTooSmall));
    }
}
