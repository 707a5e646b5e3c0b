//! A walk over the elements of a DICOM file that checks every declared value length against
//! the bytes the file has left, before dicom-rs parses it: dicom-rs (0.10) reserves a value's
//! declared length before reading it, so a corrupt length would ask for up to 4 GiB. The walk
//! enters sequences and items (defined or undefined length) and the fragments of encapsulated
//! pixel data; it reads no value.

/// Explicit-VR value representations whose length takes 4 bytes (after 2 reserved ones).
const LONG_VRS: [&[u8; 2]; 13] =
    [b"OB", b"OD", b"OF", b"OL", b"OV", b"OW", b"SQ", b"SV", b"UC", b"UN", b"UR", b"UT", b"UV"];

const UNDEFINED: u32 = 0xFFFF_FFFF;
const IMPLICIT_LE: &str = "1.2.840.10008.1.2";
const EXPLICIT_BE: &str = "1.2.840.10008.1.2.2";
const DEFLATED: &str = "1.2.840.10008.1.2.1.99";

/// How the data set is encoded.
#[derive(Clone, Copy)]
struct Encoding {
    explicit: bool,
    big_endian: bool,
}

/// Why the file's element lengths cannot be right, naming the first element whose declared
/// length runs past the end of the file; `Ok` when they can (or the file is not one this walk
/// reads: no `DICM` preamble, a deflated data set; dicom-rs then says what it finds).
pub(crate) fn check(bytes: &[u8]) -> Result<(), String> {
    if bytes.get(128..132) != Some(b"DICM") {
        return Ok(());
    }
    let meta = Encoding { explicit: true, big_endian: false };
    let mut pos = 132;
    let mut syntax = String::new();
    // The file meta group (always explicit VR little endian).
    while let Some((group, element, len, head)) = element_header(bytes, pos, meta)? {
        if group != 0x0002 {
            break;
        }
        let start = pos + head;
        let value = fits(bytes, start, len, group, element)?;
        if element == 0x0010 {
            syntax = String::from_utf8_lossy(value).trim_end_matches(['\0', ' ']).to_string();
        }
        pos = start + value.len();
    }
    let encoding = match syntax.as_str() {
        DEFLATED => return Ok(()),
        IMPLICIT_LE => Encoding { explicit: false, big_endian: false },
        EXPLICIT_BE => Encoding { explicit: true, big_endian: true },
        _ => Encoding { explicit: true, big_endian: false },
    };
    walk(bytes, pos, encoding)
}

/// Walks the elements from `pos` to the end of the file.
fn walk(bytes: &[u8], mut pos: usize, enc: Encoding) -> Result<(), String> {
    // Encapsulated pixel data: its items hold fragments, not elements, until its delimiter.
    let mut fragments = false;
    while let Some((group, element, len, head)) = element_header(bytes, pos, enc)? {
        let start = pos + head;
        let item_tag = group == 0xFFFE;
        if item_tag && element == 0xE0DD {
            fragments = false;
            pos = start;
        } else if item_tag && !fragments {
            // An item of a sequence, or a delimiter: its content (if any) is elements.
            if len != UNDEFINED {
                fits(bytes, start, len, group, element)?;
            }
            pos = start;
        } else if len == UNDEFINED {
            // A sequence of undefined length, or encapsulated pixel data: go inside.
            fragments = (group, element) == (0x7FE0, 0x0010);
            pos = start;
        } else if !item_tag && is_sequence(bytes, pos, enc) {
            // A defined-length sequence (explicit SQ): its items are walked as elements.
            fits(bytes, start, len, group, element)?;
            pos = start;
        } else {
            pos = start + fits(bytes, start, len, group, element)?.len();
        }
    }
    Ok(())
}

/// Whether the explicit-VR element at `pos` is a sequence.
fn is_sequence(bytes: &[u8], pos: usize, enc: Encoding) -> bool {
    enc.explicit && bytes.get(pos + 4..pos + 6) == Some(b"SQ")
}

/// The value of `len` bytes at `start`, or the error for a length past the end of the file.
fn fits(bytes: &[u8], start: usize, len: u32, group: u16, element: u16) -> Result<&[u8], String> {
    let left = bytes.len().saturating_sub(start);
    bytes.get(start..start.saturating_add(len as usize)).ok_or_else(|| {
        format!(
            "element ({group:04X},{element:04X}) declares {len} bytes, but the file has {left} left after it: \
             the file is truncated or corrupt"
        )
    })
}

/// The tag, value length and header size of the element at `pos`; `None` at the end of the
/// file. A header cut short by the end of the file is an error.
fn element_header(bytes: &[u8], pos: usize, enc: Encoding) -> Result<Option<(u16, u16, u32, usize)>, String> {
    if pos >= bytes.len() {
        return Ok(None);
    }
    let cut = || format!("the file ends inside an element header at byte {pos}");
    let u16_at = |p: usize| -> Result<u16, String> {
        let b: [u8; 2] = bytes.get(p..p + 2).ok_or_else(cut)?.try_into().map_err(|_| cut())?;
        Ok(if enc.big_endian { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) })
    };
    let u32_at = |p: usize| -> Result<u32, String> {
        let b: [u8; 4] = bytes.get(p..p + 4).ok_or_else(cut)?.try_into().map_err(|_| cut())?;
        Ok(if enc.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) })
    };
    let (group, element) = (u16_at(pos)?, u16_at(pos + 2)?);
    // Items and delimiters have no VR in any encoding.
    if group == 0xFFFE || !enc.explicit {
        return Ok(Some((group, element, u32_at(pos + 4)?, 8)));
    }
    let vr = bytes.get(pos + 4..pos + 6).ok_or_else(cut)?;
    if LONG_VRS.iter().any(|v| v.as_slice() == vr) {
        Ok(Some((group, element, u32_at(pos + 8)?, 12)))
    } else {
        Ok(Some((group, element, u32::from(u16_at(pos + 6)?), 8)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file: preamble, meta group with the transfer syntax, then `body`.
    fn file(syntax: &str, body: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8; 128];
        b.extend_from_slice(b"DICM");
        let mut uid = syntax.as_bytes().to_vec();
        if uid.len() % 2 == 1 {
            uid.push(0);
        }
        b.extend_from_slice(&[0x02, 0x00, 0x10, 0x00, b'U', b'I']);
        b.extend_from_slice(&(uid.len() as u16).to_le_bytes());
        b.extend_from_slice(&uid);
        b.extend_from_slice(body);
        b
    }

    fn explicit(tag: (u16, u16), vr: &[u8; 2], value: &[u8], declared: Option<u32>) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&tag.0.to_le_bytes());
        b.extend_from_slice(&tag.1.to_le_bytes());
        b.extend_from_slice(vr);
        let len = declared.unwrap_or(value.len() as u32);
        if LONG_VRS.contains(&vr) {
            b.extend_from_slice(&[0, 0]);
            b.extend_from_slice(&len.to_le_bytes());
        } else {
            b.extend_from_slice(&(len as u16).to_le_bytes());
        }
        b.extend_from_slice(value);
        b
    }

    #[test]
    fn lengths_within_the_file_pass_and_one_past_its_end_is_named() {
        let ok =
            [explicit((0x0010, 0x0010), b"PN", b"DOE^JOHN", None), explicit((0x7FE0, 0x0010), b"OW", &[0; 8], None)]
                .concat();
        assert_eq!(check(&file("1.2.840.10008.1.2.1", &ok)), Ok(()));
        let bad = explicit((0x0008, 0x103E), b"UT", b"abc", Some(0x4000_0000));
        let err = check(&file("1.2.840.10008.1.2.1", &bad)).unwrap_err();
        assert!(err.contains("(0008,103E) declares 1073741824 bytes"), "{err}");
        // Implicit VR: every length is 4 bytes.
        let mut implicit = vec![0x10, 0x00, 0x10, 0x00];
        implicit.extend_from_slice(&0x7000_0000u32.to_le_bytes());
        implicit.extend_from_slice(b"DOE^");
        assert!(check(&file(IMPLICIT_LE, &implicit)).unwrap_err().contains("(0010,0010)"));
        // Inside a sequence of undefined length, and in the fragments of encapsulated pixel data.
        let mut seq = explicit((0x0008, 0x1140), b"SQ", &[], Some(UNDEFINED));
        seq.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0]);
        seq.extend_from_slice(&UNDEFINED.to_le_bytes());
        seq.extend(explicit((0x0008, 0x1150), b"UI", b"1.2", Some(0x7FFF)));
        assert!(check(&file("1.2.840.10008.1.2.1", &seq)).unwrap_err().contains("(0008,1150)"));
        let mut pixels = explicit((0x7FE0, 0x0010), b"OB", &[], Some(UNDEFINED));
        for (len, data) in [(0u32, &[][..]), (4, &[1, 2, 3, 4][..])] {
            pixels.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0]);
            pixels.extend_from_slice(&len.to_le_bytes());
            pixels.extend_from_slice(data);
        }
        pixels.extend_from_slice(&[0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
        assert_eq!(check(&file("1.2.840.10008.1.2.4.50", &pixels)), Ok(()));
        let n = pixels.len();
        pixels[n - 16..n - 12].copy_from_slice(&0x6000_0000u32.to_le_bytes());
        assert!(check(&file("1.2.840.10008.1.2.4.50", &pixels)).is_err());
        // A header cut short.
        assert!(check(&file("1.2.840.10008.1.2.1", &[0x10, 0x00, 0x10])).unwrap_err().contains("ends inside"));
    }
}
