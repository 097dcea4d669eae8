//! A snapshot: the picture the window shows, as an 8-bit RGB PNG, with what it shows in text
//! chunks (`russ.*` keywords), written to a temporary file beside the target and renamed, so a
//! reader never sees half a file.

use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Why a snapshot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    #[error("no picture shown yet")]
    Nothing,
    #[error("the snapshot path must be absolute, got {0}")]
    Relative(PathBuf),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot encode {path}: {source}")]
    Encode {
        path: PathBuf,
        source: png::EncodingError,
    },
}

/// Writes `buffer` (`size` px, 0RGB) to `path` with `texts` as `(keyword, text)` chunks.
pub fn write(
    path: &Path,
    buffer: &[u32],
    size: [u32; 2],
    texts: &[(&str, String)],
) -> Result<(), SnapshotError> {
    if buffer.is_empty() || buffer.len() != (size[0] * size[1]) as usize {
        return Err(SnapshotError::Nothing);
    }
    if !path.is_absolute() {
        return Err(SnapshotError::Relative(path.to_path_buf()));
    }
    let partial = path.with_extension("png.partial");
    let io = |source| SnapshotError::Write {
        path: partial.clone(),
        source,
    };
    let encode = |source| SnapshotError::Encode {
        path: partial.clone(),
        source,
    };
    let file = std::fs::File::create(&partial).map_err(io)?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), size[0], size[1]);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    for (keyword, text) in texts {
        encoder
            .add_text_chunk(keyword.to_string(), text.clone())
            .map_err(encode)?;
    }
    let mut writer = encoder.write_header().map_err(encode)?;
    let rgb: Vec<u8> = buffer
        .iter()
        .flat_map(|&p| [(p >> 16) as u8, (p >> 8) as u8, p as u8])
        .collect();
    writer.write_image_data(&rgb).map_err(encode)?;
    writer.finish().map_err(encode)?;
    std::fs::rename(&partial, path).map_err(|source| SnapshotError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_snapshot_reads_back_with_its_pixels_and_texts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shot.png");
        let buffer = vec![0x00ff_8001u32, 0x0000_0000, 0x0001_0203, 0x00ff_ffff];
        write(&path, &buffer, [2, 2], &[("russ.frame_seq", "17".into())]).unwrap();
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let text = &reader.info().uncompressed_latin1_text;
        assert_eq!(text[0].keyword, "russ.frame_seq");
        assert_eq!(text[0].text, "17");
        let mut data = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut data).unwrap();
        assert_eq!(&data[..6], &[0xff, 0x80, 0x01, 0, 0, 0]);
        assert!(!dir.path().join("shot.png.partial").exists());
        assert!(matches!(
            write(Path::new("rel.png"), &buffer, [2, 2], &[]),
            Err(SnapshotError::Relative(_))
        ));
        assert!(matches!(
            write(&path, &[], [0, 0], &[]),
            Err(SnapshotError::Nothing)
        ));
    }
}
