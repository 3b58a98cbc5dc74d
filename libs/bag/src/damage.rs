//! Where a damaged MCAP file is damaged. The streaming reader reads ahead (whole chunks,
//! buffered input), so when it fails, the byte it had consumed is not where the damage is.
//! This walks the file record by record, as the MCAP format lays it out (opcode u8,
//! length u64 little endian, body), checking what the reader checks: lengths against the
//! file, chunk decompression and CRCs, the records inside each chunk, the fields of schema
//! and channel records, and the data section CRC. It reports the first damaged record:
//! its kind and the offset where it starts.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

/// The first damaged record of a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The record kind (`chunk`, `schema`, …; `record` when its opcode is unknown).
    pub record: String,
    /// Byte offset of the record's start (its opcode) in the file.
    pub offset: u64,
    pub reason: String,
}

fn kind(opcode: u8) -> &'static str {
    match opcode {
        0x01 => "header",
        0x02 => "footer",
        0x03 => "schema",
        0x04 => "channel",
        0x05 => "message",
        0x06 => "chunk",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0A => "attachment index",
        0x0B => "statistics",
        0x0C => "metadata",
        0x0D => "metadata index",
        0x0E => "summary offset",
        0x0F => "data end",
        _ => "record",
    }
}

/// A bounds-checked cursor over a record body.
struct Fields<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err(format!(
                "{what} ({n} bytes at byte {} of the record) runs past its end ({} bytes)",
                self.at,
                self.b.len()
            ));
        };
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u16(&mut self, what: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(
            self.take(2, what)?
                .try_into()
                .map_err(|_| what.to_owned())?,
        ))
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(
            self.take(4, what)?
                .try_into()
                .map_err(|_| what.to_owned())?,
        ))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8, what)?
                .try_into()
                .map_err(|_| what.to_owned())?,
        ))
    }
    fn string(&mut self, what: &str) -> Result<&'a str, String> {
        let n = self.u32(what)? as usize;
        std::str::from_utf8(self.take(n, what)?).map_err(|_| format!("{what} is not UTF-8"))
    }
    fn bytes32(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }
    fn map(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)? as usize;
        let mut m = Fields {
            b: self.take(n, what)?,
            at: 0,
        };
        while m.at < m.b.len() {
            m.string(what)?;
            m.string(what)?;
        }
        Ok(())
    }
}

/// The fields of a schema, channel or message record, checked against its length.
fn check_fields(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields { b: body, at: 0 };
    match opcode {
        0x03 => {
            f.u16("schema id")?;
            f.string("schema name")?;
            f.string("schema encoding")?;
            f.bytes32("schema data")?;
        }
        0x04 => {
            f.u16("channel id")?;
            f.u16("schema id")?;
            f.string("topic")?;
            f.string("message encoding")?;
            f.map("channel metadata")?;
        }
        0x05 => {
            f.u16("channel id")?;
            f.u32("sequence")?;
            f.u64("log time")?;
            f.u64("publish time")?;
        }
        _ => return Ok(()),
    }
    if opcode != 0x05 && f.at != body.len() {
        return Err(format!("{} bytes left after its fields", body.len() - f.at));
    }
    Ok(())
}

/// A chunk's body: header fields, decompression, CRC, then the records inside. The error
/// names the record inside the chunk when that is what is damaged.
fn check_chunk(body: &[u8]) -> Result<(), (Option<&'static str>, String)> {
    check_chunk_inner(body).map_err(|e| match e {
        Inner::Chunk(r) => (None, r),
        Inner::Record(k, r) => (Some(k), r),
    })
}

enum Inner {
    Chunk(String),
    Record(&'static str, String),
}

impl From<String> for Inner {
    fn from(s: String) -> Self {
        Inner::Chunk(s)
    }
}

fn check_chunk_inner(body: &[u8]) -> Result<(), Inner> {
    let mut f = Fields { b: body, at: 0 };
    f.u64("message start time")?;
    f.u64("message end time")?;
    let size = f.u64("uncompressed size")?;
    let crc = f.u32("uncompressed CRC")?;
    let compression = f.string("compression")?.to_owned();
    let n = f.u64("records length")? as usize;
    let records = f.take(n, "records")?;
    let data = match compression.as_str() {
        "" => records.to_vec(),
        "zstd" => {
            let mut out = Vec::with_capacity(size.min(1 << 30) as usize);
            zstd::stream::copy_decode(records, &mut out)
                .map_err(|e| format!("its zstd data does not decompress ({e})"))?;
            out
        }
        other => return Err(format!("compression {other:?} is not supported").into()),
    };
    if data.len() as u64 != size {
        return Err(format!(
            "it decompresses to {} bytes, not the {size} it declares",
            data.len()
        )
        .into());
    }
    if crc != 0 {
        let got = crc32fast::hash(&data);
        if got != crc {
            return Err(
                format!("CRC mismatch: it declares {crc:08x}, its data has {got:08x}").into(),
            );
        }
    }
    let mut at = 0usize;
    while at < data.len() {
        if data.len() - at < 9 {
            return Err(format!("a record header at byte {at} of its data is cut off").into());
        }
        let opcode = data[at];
        let len = u64::from_le_bytes(data[at + 1..at + 9].try_into().unwrap_or_default());
        let body_at = at + 9;
        if len > (data.len() - body_at) as u64 {
            return Err(Inner::Record(
                kind(opcode),
                format!(
                    "at byte {at} of the chunk's data it declares {len} bytes, {} are left",
                    data.len() - body_at
                ),
            ));
        }
        let inner = &data[body_at..body_at + len as usize];
        check_fields(opcode, inner).map_err(|e| {
            Inner::Record(
                kind(opcode),
                format!("at byte {at} of the chunk's data: {e}"),
            )
        })?;
        at = body_at + len as usize;
    }
    Ok(())
}

/// The first damaged record of the MCAP file at `path` (`len` bytes), or None when the
/// walk finds nothing wrong.
pub fn locate(path: &Path, len: u64) -> Option<Damage> {
    let mut r = BufReader::with_capacity(1 << 16, File::open(path).ok()?);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).ok()?;
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&magic);
    let mut offset = 8u64;
    let damage = |record: &str, offset: u64, reason: String| {
        Some(Damage {
            record: record.to_owned(),
            offset,
            reason,
        })
    };
    loop {
        let left = len - offset;
        if left == 0 {
            return damage("footer", offset, "the file ends before its footer".into());
        }
        let mut head = [0u8; 9];
        if left < 9 || r.read_exact(&mut head).is_err() {
            return damage(
                "record",
                offset,
                "the file ends inside a record header (truncated)".into(),
            );
        }
        let opcode = head[0];
        let body_len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        let name = kind(opcode);
        if body_len > left - 9 {
            return damage(
                name,
                offset,
                format!(
                    "it declares {body_len} bytes, the file has {} left{}",
                    left - 9,
                    if body_len > len {
                        " (a bogus length)"
                    } else {
                        " (truncated)"
                    }
                ),
            );
        }
        let mut body = vec![0u8; body_len as usize];
        if r.read_exact(&mut body).is_err() {
            return damage(name, offset, "the file ends inside it (truncated)".into());
        }
        let checked = match opcode {
            0x06 => match check_chunk(&body) {
                Ok(()) => Ok(()),
                Err((None, reason)) => Err(reason),
                Err((Some(inner), reason)) => {
                    return damage(&format!("{inner} (inside a chunk)"), offset, reason);
                }
            },
            0x0F if body.len() >= 4 => {
                let stored = u32::from_le_bytes(body[..4].try_into().unwrap_or_default());
                let got = hasher.clone().finalize();
                if stored != 0 && stored != got {
                    Err(format!(
                        "data section CRC mismatch: it declares {stored:08x}, the data has {got:08x}"
                    ))
                } else {
                    Ok(())
                }
            }
            0x02 => return None,
            op => check_fields(op, &body),
        };
        if let Err(reason) = checked {
            return damage(name, offset, reason);
        }
        hasher.update(&head);
        hasher.update(&body);
        offset += 9 + body_len;
    }
}
