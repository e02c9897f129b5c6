//! The link's pre-shared key and the frame signature (docs/protocol.md,
//! "Signature"): HMAC-SHA-256 over the whole frame, truncated to its first 16
//! bytes, compared in constant time. The crypto is the `hmac` and `sha2`
//! crates'; nothing here is hand-made but the key file's format.

use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::fmt;
use std::path::{Path, PathBuf};

/// Bytes of the truncated HMAC at the end of every frame.
pub const TAG: usize = 16;
/// Bytes of a key.
pub const KEY: usize = 32;

type HmacSha256 = Hmac<Sha256>;

/// Why a key file cannot be used; each says what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KeyError {
    #[error("cannot read the key file {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error(
        "the key file {path} can be read by others (mode {mode:03o}); a key others can read is no secret: \
         run `chmod 600 {path}`, or make a new key with `tendon keygen`"
    )]
    Readable { path: PathBuf, mode: u32 },
    #[error(
        "the key file {path}, line 1: {problem}; a key is 64 hexadecimal digits (32 bytes) on one line, \
         as `tendon keygen FILE` writes it"
    )]
    Format { path: PathBuf, problem: String },
    #[error("the key file {path} is all zeros, the key of an unauthenticated link; make a key with `tendon keygen`")]
    Zero { path: PathBuf },
    #[error("cannot write the key file {path}: {reason}")]
    Write { path: PathBuf, reason: String },
    #[error("{path} exists already; a key is never overwritten (the other end may use it): choose another name")]
    Exists { path: PathBuf },
    #[error("cannot get random bytes from the system: {0}")]
    Random(String),
}

/// A link's pre-shared key. The all-zero key is the unauthenticated link's.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY]);

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Never printed: a log is no place for a secret.
        f.write_str(if self.is_unauthenticated() { "Key(none)" } else { "Key(..)" })
    }
}

impl Key {
    pub fn from_bytes(bytes: [u8; KEY]) -> Key {
        Key(bytes)
    }

    /// The key of a link without one: frames are still signed, with zeros,
    /// so that the format is one; anyone can sign them.
    pub fn unauthenticated() -> Key {
        Key([0; KEY])
    }

    pub fn is_unauthenticated(&self) -> bool {
        self.0 == [0; KEY]
    }

    /// A new random key.
    pub fn random() -> Result<Key, KeyError> {
        let mut bytes = [0u8; KEY];
        getrandom::fill(&mut bytes).map_err(|e| KeyError::Random(e.to_string()))?;
        Ok(Key(bytes))
    }

    /// The key in the file's format: 64 lower-case hex digits and a newline.
    pub fn to_hex(&self) -> String {
        let mut s: String = self.0.iter().map(|b| format!("{b:02x}")).collect();
        s.push('\n');
        s
    }

    /// Read a key file, refusing one that others can read.
    pub fn load(path: &Path) -> Result<Key, KeyError> {
        let read = |e: std::io::Error| KeyError::Read { path: path.to_path_buf(), reason: e.to_string() };
        let meta = std::fs::metadata(path).map_err(read)?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                return Err(KeyError::Readable { path: path.to_path_buf(), mode });
            }
        }
        let _ = meta;
        let text = std::fs::read_to_string(path).map_err(read)?;
        let key = Key::parse(&text).map_err(|problem| KeyError::Format { path: path.to_path_buf(), problem })?;
        if key.is_unauthenticated() {
            return Err(KeyError::Zero { path: path.to_path_buf() });
        }
        Ok(key)
    }

    /// 64 hex digits, surrounding white space allowed.
    fn parse(text: &str) -> Result<Key, String> {
        let hex = text.trim();
        if hex.len() != 2 * KEY {
            return Err(format!("found {} characters", hex.chars().count()));
        }
        let mut bytes = [0u8; KEY];
        for (i, pair) in hex.as_bytes().chunks(2).enumerate() {
            let digits = std::str::from_utf8(pair).ok().and_then(|p| u8::from_str_radix(p, 16).ok());
            bytes[i] =
                digits.ok_or_else(|| format!("\"{}\" at column {} is not hexadecimal", hex_at(hex, i), 2 * i + 1))?;
        }
        Ok(Key(bytes))
    }

    /// Write a new random key to `path`, readable by its owner only; never
    /// over an existing file.
    pub fn generate(path: &Path) -> Result<Key, KeyError> {
        use std::io::Write;
        let key = Key::random()?;
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            options.mode(0o600);
        }
        let mut file = options.open(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => KeyError::Exists { path: path.to_path_buf() },
            _ => KeyError::Write { path: path.to_path_buf(), reason: e.to_string() },
        })?;
        let write = |e: std::io::Error| KeyError::Write { path: path.to_path_buf(), reason: e.to_string() };
        file.write_all(key.to_hex().as_bytes()).map_err(write)?;
        file.sync_all().map_err(write)?;
        Ok(key)
    }
}

/// The two characters of pair `i`, for a message (the text is not all ASCII).
fn hex_at(hex: &str, i: usize) -> String {
    hex.chars().skip(2 * i).take(2).collect()
}

/// Signs and checks frames with one key. The keyed HMAC state is made once
/// and cloned per frame, which saves two SHA-256 blocks each time.
#[derive(Clone)]
pub struct Signer {
    keyed: HmacSha256,
    unauthenticated: bool,
}

impl fmt::Debug for Signer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Signer").field("unauthenticated", &self.unauthenticated).finish_non_exhaustive()
    }
}

impl Signer {
    pub fn new(key: &Key) -> Signer {
        // HMAC takes a key of any length: this cannot fail.
        let keyed =
            <HmacSha256 as Mac>::new_from_slice(&key.0).unwrap_or_else(|_| unreachable!("HMAC keys of any length"));
        Signer { keyed, unauthenticated: key.is_unauthenticated() }
    }

    /// With the all-zero key: frames anyone could have made.
    pub fn unauthenticated() -> Signer {
        Signer::new(&Key::unauthenticated())
    }

    pub fn is_unauthenticated(&self) -> bool {
        self.unauthenticated
    }

    /// The tag of `bytes`: the first 16 bytes of HMAC-SHA-256.
    pub fn tag(&self, bytes: &[u8]) -> [u8; TAG] {
        let mut mac = self.keyed.clone();
        mac.update(bytes);
        let full = mac.finalize().into_bytes();
        let mut tag = [0u8; TAG];
        tag.copy_from_slice(&full[..TAG]);
        tag
    }

    /// Whether `tag` is the tag of `bytes`, compared in constant time.
    pub fn verify(&self, bytes: &[u8], tag: &[u8]) -> bool {
        let mut mac = self.keyed.clone();
        mac.update(bytes);
        mac.verify_truncated_left(tag).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_sha256_is_the_standard_one() {
        // RFC 4231, test case 2: key "Jefe", data "what do ya want for nothing?".
        let keyed = <HmacSha256 as Mac>::new_from_slice(b"Jefe").expect("any length");
        let signer = Signer { keyed, unauthenticated: false };
        let tag = signer.tag(b"what do ya want for nothing?");
        let expected = [0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95, 0x75, 0xc7];
        assert_eq!(tag, expected);
        assert!(signer.verify(b"what do ya want for nothing?", &expected));
        assert!(!signer.verify(b"what do ya want for nothing!", &expected));
    }

    #[test]
    fn key_files_are_private_and_well_formed() {
        let dir = std::env::temp_dir().join(format!("tendon-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("link.key");
        let _ = std::fs::remove_file(&path);
        let key = Key::generate(&path).expect("generated");
        assert_eq!(Key::load(&path).expect("loads"), key);
        assert!(matches!(Key::generate(&path), Err(KeyError::Exists { .. })));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).expect("chmod");
            let e = Key::load(&path).expect_err("readable by others");
            assert!(e.to_string().contains("chmod 600"), "{e}");
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).expect("chmod");
        }
        std::fs::write(&path, "abc\n").expect("write");
        assert!(Key::load(&path).expect_err("short").to_string().contains("64 hexadecimal digits"));
        std::fs::write(&path, format!("{}\n", "0".repeat(64))).expect("write");
        assert!(matches!(Key::load(&path), Err(KeyError::Zero { .. })));
        std::fs::write(&path, format!("{}zz\n", "0".repeat(62))).expect("write");
        assert!(Key::load(&path).expect_err("not hex").to_string().contains("column 63"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
