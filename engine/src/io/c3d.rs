//! A reader for C3D motion-capture files (<https://www.c3d.org>).
//!
//! Written here rather than taken from a crate: `c3dio` 0.8 gets event times wrong and loses
//! the missing-marker flag in float files (`shared/guide/stack.md`, "C3D").
//!
//! What is read:
//! - the header (512-byte block 1): point count, analog samples, first and last frame, scale,
//!   data start, frame rate and the 18 legacy header events;
//! - the parameter section: every group and parameter, all four types (char, byte, int16,
//!   float), any number of dimensions, strings as arrays of fixed-width rows;
//! - Intel (little-endian IEEE) and DEC (little-endian words, VAX F-floats) files.
//!   MIPS/SGI (big-endian) files are refused with [`C3dError::UnsupportedProcessor`];
//! - 3-D points in scaled-integer and float formats, with residuals; a negative residual word
//!   is the missing-marker flag and gives `None`;
//! - point labels (`POINT:LABELS`, `LABELS2`, …), subject prefixes (`SUBJECTS`), rates,
//!   units, the first frame;
//! - analog channels, scaled as `(raw − offset) × scale × gen_scale`;
//! - the `EVENT` group: labels, contexts and times stored as (minutes, seconds) rows.
//!   Event times are absolute capture times: the index of an event in the stored frames is
//!   `round(time_s × rate) − first_frame` (`shared/data/PROVENANCE.md`, "Events").
//!
//! The reader never panics on any input: every read is bounds-checked and every allocation is
//! checked against the size of the file first.

use std::path::{Path, PathBuf};

/// Size of a C3D block in bytes.
const BLOCK_BYTES: usize = 512;

/// Processor-type codes stored in byte 4 of the parameter section (83 + type).
const PROCESSOR_INTEL: u8 = 84;
const PROCESSOR_DEC: u8 = 85;
const PROCESSOR_MIPS: u8 = 86;

/// The key byte in byte 2 of the header and of the parameter section.
const C3D_KEY: u8 = 0x50;

/// Number of legacy event slots in the header.
const HEADER_EVENT_SLOTS: usize = 18;

/// Everything that can go wrong reading a C3D file.
///
/// Variants are grouped by who must act: the file system, a file that is not (or not a whole)
/// C3D file, and C3D variants this reader does not support.
#[derive(Debug, thiserror::Error)]
pub enum C3dError {
    /// The file could not be read from disk.
    #[error("cannot read the C3D file: {source}: {path}")]
    Io {
        /// The underlying error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// The file is too short to hold what it declares.
    #[error("truncated C3D file: the {what} needs {needed_bytes} bytes but the file has {file_bytes}: {path}")]
    Truncated {
        /// What was being read.
        what: String,
        /// Bytes needed from the start of the file.
        needed_bytes: u64,
        /// Bytes in the file.
        file_bytes: u64,
        /// The file.
        path: PathBuf,
    },
    /// The key byte 0x50 is missing: not a C3D file.
    #[error("not a C3D file: byte 2 of {section} is {found:#04x}, expected 0x50: {path}")]
    NotC3d {
        /// `header` or `parameter section`.
        section: &'static str,
        /// The byte found.
        found: u8,
        /// The file.
        path: PathBuf,
    },
    /// The processor type is MIPS (big-endian) or unknown.
    #[error("unsupported C3D processor type {code} ({name}); only Intel (84) and DEC (85) files are read, convert the file to Intel format: {path}")]
    UnsupportedProcessor {
        /// The code found (84 Intel, 85 DEC, 86 MIPS).
        code: u8,
        /// `MIPS/SGI big-endian` or `unknown`.
        name: &'static str,
        /// The file.
        path: PathBuf,
    },
    /// The header holds values that cannot describe a file.
    #[error("invalid C3D header: {reason}: {path}")]
    BadHeader {
        /// What is wrong.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// The parameter section is malformed.
    #[error("malformed C3D parameter section: {reason}: {path}")]
    BadParameter {
        /// What is wrong.
        reason: String,
        /// The file.
        path: PathBuf,
    },
}

/// Byte order and float format of a C3D file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProcessorType {
    /// Little-endian integers, IEEE floats.
    Intel,
    /// Little-endian integers, DEC VAX F-floats.
    Dec,
}

/// The values of one parameter, in the file's type.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamData {
    /// Type −1: characters (strings are rows of `dims[0]` characters).
    Char(Vec<u8>),
    /// Type 1: bytes.
    Byte(Vec<u8>),
    /// Type 2: 16-bit integers.
    Int16(Vec<i16>),
    /// Type 4: floats.
    Float(Vec<f32>),
}

/// One parameter of a group.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    /// Name, upper case as stored.
    pub name: String,
    /// Free-text description.
    pub description: String,
    /// Dimensions, first varying fastest; empty for a scalar.
    pub dims: Vec<usize>,
    /// The values.
    pub data: ParamData,
}

impl Parameter {
    /// The values as strings: rows of `dims[0]` characters, trailing spaces and NULs removed.
    ///
    /// A non-character parameter gives its numbers formatted as text.
    pub fn strings(&self) -> Vec<String> {
        match &self.data {
            ParamData::Char(bytes) => {
                let width = self.dims.first().copied().unwrap_or(bytes.len()).max(1);
                if bytes.is_empty() {
                    return Vec::new();
                }
                bytes
                    .chunks(width)
                    .map(|row| {
                        String::from_utf8_lossy(row)
                            .trim_end_matches([' ', '\0'])
                            .trim_start_matches('\0')
                            .to_string()
                    })
                    .collect()
            }
            _ => self.numbers().iter().map(|v| v.to_string()).collect(),
        }
    }

    /// The values as numbers (characters give an empty list).
    pub fn numbers(&self) -> Vec<f64> {
        match &self.data {
            ParamData::Char(_) => Vec::new(),
            ParamData::Byte(v) => v.iter().map(|&b| f64::from(b)).collect(),
            ParamData::Int16(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ParamData::Float(v) => v.iter().map(|&x| f64::from(x)).collect(),
        }
    }

    /// The first value as a number, if any.
    pub fn first_number(&self) -> Option<f64> {
        self.numbers().first().copied()
    }

    /// The values as unsigned 16-bit integers (int16 parameters reinterpreted, as counts such
    /// as `POINT:FRAMES` above 32767 are stored); floats and bytes are converted.
    pub fn unsigned(&self) -> Vec<u32> {
        match &self.data {
            ParamData::Int16(v) => v.iter().map(|&x| u32::from(x as u16)).collect(),
            _ => self
                .numbers()
                .iter()
                .map(|&x| {
                    if x.is_finite() && x >= 0.0 {
                        x as u32
                    } else {
                        0
                    }
                })
                .collect(),
        }
    }
}

/// A parameter group.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// Name, upper case as stored.
    pub name: String,
    /// Free-text description.
    pub description: String,
    /// The group's parameters, in file order.
    pub parameters: Vec<Parameter>,
}

/// Every parameter group of a file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Parameters {
    /// The groups, in file order.
    pub groups: Vec<Group>,
    /// Whether byte 2 of the parameter section held the key 0x50.
    pub key_ok: bool,
}

impl Parameters {
    /// The group named `group` (case-insensitive).
    pub fn group(&self, group: &str) -> Option<&Group> {
        self.groups
            .iter()
            .find(|g| g.name.eq_ignore_ascii_case(group))
    }

    /// The parameter `group:name` (case-insensitive).
    pub fn get(&self, group: &str, name: &str) -> Option<&Parameter> {
        self.group(group)?
            .parameters
            .iter()
            .find(|p| p.name.eq_ignore_ascii_case(name))
    }

    /// The strings of `group:name`, or an empty list.
    pub fn strings(&self, group: &str, name: &str) -> Vec<String> {
        self.get(group, name)
            .map(Parameter::strings)
            .unwrap_or_default()
    }

    /// The first string of `group:name` that is not empty.
    pub fn string(&self, group: &str, name: &str) -> Option<String> {
        self.strings(group, name)
            .into_iter()
            .find(|s| !s.is_empty())
    }

    /// The first number of `group:name`.
    pub fn number(&self, group: &str, name: &str) -> Option<f64> {
        self.get(group, name)?.first_number()
    }

    /// Strings of `group:NAME`, `NAME2`, `NAME3`, … concatenated (labels beyond 255 entries
    /// continue in numbered parameters).
    pub fn strings_continued(&self, group: &str, name: &str) -> Vec<String> {
        let mut out = self.strings(group, name);
        for k in 2.. {
            match self.get(group, &format!("{name}{k}")) {
                Some(p) => out.extend(p.strings()),
                None => break,
            }
        }
        out
    }
}

/// The fixed 512-byte header of a C3D file, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// 1-based block number of the parameter section.
    pub parameter_block: u8,
    /// Number of 3-D points per frame.
    pub point_count: u16,
    /// Analog values per 3-D frame (channels × samples per frame).
    pub analog_values_per_frame: u16,
    /// First frame number as stored (normally 1-based).
    pub first_frame_raw: u16,
    /// Last frame number as stored (65535 when it overflowed).
    pub last_frame_raw: u16,
    /// Maximum interpolation gap, frames.
    pub max_interpolation_gap: u16,
    /// Point scale; negative means float data.
    pub scale: f32,
    /// 1-based block number of the data section.
    pub data_block: u16,
    /// Analog samples per 3-D frame, per channel.
    pub analog_samples_per_frame: u16,
    /// Point frame rate, Hz.
    pub frame_rate_hz: f32,
    /// Legacy header events (at most 18).
    pub events: Vec<HeaderEvent>,
}

/// One of the header's legacy events.
#[derive(Clone, Debug, PartialEq)]
pub struct HeaderEvent {
    /// Four-character label.
    pub label: String,
    /// Time in seconds.
    pub time_s: f64,
    /// Whether the display flag is on.
    pub displayed: bool,
}

/// One measured position of a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointSample {
    /// Position (x, y, z) in the file's `POINT:UNITS`, lab frame.
    pub position: [f64; 3],
    /// Residual in the same units (0 when the writer stored none).
    pub residual: f64,
}

/// One event of the `EVENT` group.
#[derive(Clone, Debug, PartialEq)]
pub struct C3dEvent {
    /// Label, e.g. `Foot Strike` or `LHS`.
    pub label: String,
    /// Context, e.g. `Left`, `Right`, `General`, or empty.
    pub context: String,
    /// Absolute capture time in seconds (minutes × 60 + seconds).
    pub time_s: f64,
    /// Index into the stored frames: `round(time_s × rate) − first_frame` (may fall outside).
    pub frame_index: i64,
}

/// A whole C3D file, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct C3dFile {
    /// Byte order and float format.
    pub processor: ProcessorType,
    /// The header as stored.
    pub header: Header,
    /// All parameter groups.
    pub parameters: Parameters,
    /// Point frame rate, Hz.
    pub point_rate_hz: f64,
    /// 0-based number of the first stored frame in the capture (header value − 1).
    pub first_frame: u32,
    /// Number of stored frames.
    pub frame_count: usize,
    /// Point labels, one per point, trailing spaces removed.
    pub labels: Vec<String>,
    /// `POINT:UNITS` (e.g. `mm`, `m`), `None` when the file has none.
    pub point_units: Option<String>,
    /// Point samples, frame-major: `points[frame * labels.len() + point]`; `None` = missing.
    pub points: Vec<Option<PointSample>>,
    /// Analog rate, Hz: `ANALOG:RATE`, or else point rate × samples per frame (0 without
    /// channels). The samples in [`C3dFile::analog`] always follow the header's layout.
    pub analog_rate_hz: f64,
    /// Analog channel labels.
    pub analog_labels: Vec<String>,
    /// Analog channel units (may be shorter than the labels).
    pub analog_units: Vec<String>,
    /// Analog samples per 3-D frame, per channel.
    pub analog_samples_per_frame: usize,
    /// Scaled analog values, sample-major: `analog[sample * channels + channel]`.
    pub analog: Vec<f64>,
    /// Events of the `EVENT` group, in file order.
    pub events: Vec<C3dEvent>,
    /// Byte range of the data section the header describes (points and analog, all frames).
    pub data_section: std::ops::Range<usize>,
    /// Things the reader worked around (missing units, label count mismatches …).
    pub warnings: Vec<String>,
}

impl C3dFile {
    /// Reads and decodes the C3D file at `path`.
    ///
    /// # Errors
    /// [`C3dError::Io`] when the file cannot be read; otherwise as [`C3dFile::from_bytes`].
    pub fn read(path: &Path) -> Result<Self, C3dError> {
        let bytes = std::fs::read(path).map_err(|source| C3dError::Io {
            source,
            path: path.to_path_buf(),
        })?;
        Self::from_bytes_at(&bytes, path)
    }

    /// Decodes a C3D file held in memory; errors name the path `<memory>`.
    ///
    /// # Errors
    /// Any [`C3dError`] but `Io`: truncated or malformed data, MIPS files.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, C3dError> {
        Self::from_bytes_at(bytes, Path::new("<memory>"))
    }

    /// Decodes a C3D file held in memory; `path` is only used in error messages.
    ///
    /// # Errors
    /// As [`C3dFile::from_bytes`].
    pub fn from_bytes_at(bytes: &[u8], path: &Path) -> Result<Self, C3dError> {
        Decoder { bytes, path }.decode()
    }

    /// Number of points per frame.
    pub fn point_count(&self) -> usize {
        self.labels.len()
    }

    /// Number of analog channels.
    pub fn analog_channel_count(&self) -> usize {
        self.analog_labels.len()
    }

    /// The sample of point `point` in stored frame `frame`, `None` when missing or out of range.
    pub fn point(&self, frame: usize, point: usize) -> Option<PointSample> {
        if point >= self.labels.len() {
            return None;
        }
        let index = frame.checked_mul(self.labels.len())?.checked_add(point)?;
        self.points.get(index).copied().flatten()
    }

    /// Subject label prefixes (`SUBJECTS:LABEL_PREFIXES`, e.g. `Matt:`), empty ones removed.
    pub fn subject_prefixes(&self) -> Vec<String> {
        self.parameters
            .strings("SUBJECTS", "LABEL_PREFIXES")
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect()
    }

    /// The index of the point called `label`, matched exactly, then case-insensitively after
    /// removing any subject prefix (`Matt:RKNE` matches `RKNE`), first match wins.
    pub fn point_index(&self, label: &str) -> Option<usize> {
        let wanted = label.trim();
        if let Some(i) = self.labels.iter().position(|l| l == wanted) {
            return Some(i);
        }
        self.labels
            .iter()
            .position(|l| strip_prefix(l).eq_ignore_ascii_case(strip_prefix(wanted)))
    }

    /// The whole trajectory of point `point`, one entry per stored frame.
    pub fn trajectory(&self, point: usize) -> Vec<Option<[f64; 3]>> {
        (0..self.frame_count)
            .map(|f| self.point(f, point).map(|s| s.position))
            .collect()
    }

    /// Time in seconds of stored frame `frame` relative to the first stored frame.
    pub fn frame_time_s(&self, frame: usize) -> f64 {
        frame as f64 / self.point_rate_hz
    }

    /// The samples of analog channel `channel`, scaled, at the analog rate.
    pub fn analog_channel(&self, channel: usize) -> Vec<f64> {
        let n = self.analog_labels.len();
        if channel >= n {
            return Vec::new();
        }
        self.analog
            .iter()
            .skip(channel)
            .step_by(n)
            .copied()
            .collect()
    }
}

/// A label without its subject prefix (everything up to the last `:`).
pub fn strip_prefix(label: &str) -> &str {
    label
        .rsplit_once(':')
        .map_or(label, |(_, rest)| rest)
        .trim()
}

/// Converts a DEC VAX F-float, given as the 4 bytes stored in the file, to a number.
///
/// VAX F: sign bit, 8-bit exponent with bias 128, 23-bit fraction with a hidden leading 0.1₂,
/// stored as two little-endian 16-bit words, the one holding sign and exponent first.
pub fn f32_from_dec(bytes: [u8; 4]) -> f32 {
    let bits = u32::from(bytes[1]) << 24
        | u32::from(bytes[0]) << 16
        | u32::from(bytes[3]) << 8
        | u32::from(bytes[2]);
    let sign = if bits >> 31 == 1 { -1.0 } else { 1.0 };
    let exponent = ((bits >> 23) & 0xff) as i32;
    let fraction = bits & 0x7f_ffff;
    if exponent == 0 {
        // Zero (sign 0) or the reserved operand (sign 1); neither is a number to keep.
        return 0.0;
    }
    let mantissa = 0.5 + f64::from(fraction) / f64::from(1u32 << 24);
    (sign * mantissa * 2f64.powi(exponent - 128)) as f32
}

/// Bounds-checked little-endian reads that name what they read when they fail.
struct Decoder<'a> {
    bytes: &'a [u8],
    path: &'a Path,
}

impl Decoder<'_> {
    fn truncated(&self, what: &str, needed: usize) -> C3dError {
        C3dError::Truncated {
            what: what.to_string(),
            needed_bytes: needed as u64,
            file_bytes: self.bytes.len() as u64,
            path: self.path.to_path_buf(),
        }
    }

    fn slice(&self, offset: usize, len: usize, what: &str) -> Result<&[u8], C3dError> {
        let end = offset
            .checked_add(len)
            .ok_or_else(|| self.truncated(what, usize::MAX))?;
        self.bytes
            .get(offset..end)
            .ok_or_else(|| self.truncated(what, end))
    }

    fn u8_at(&self, offset: usize, what: &str) -> Result<u8, C3dError> {
        Ok(self.slice(offset, 1, what)?[0])
    }

    fn u16_at(&self, offset: usize, what: &str) -> Result<u16, C3dError> {
        let b = self.slice(offset, 2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn f32_at(&self, offset: usize, processor: ProcessorType, what: &str) -> Result<f32, C3dError> {
        let b = self.slice(offset, 4, what)?;
        Ok(f32_from(processor, [b[0], b[1], b[2], b[3]]))
    }

    fn bad_header(&self, reason: String) -> C3dError {
        C3dError::BadHeader {
            reason,
            path: self.path.to_path_buf(),
        }
    }

    fn bad_parameter(&self, reason: String) -> C3dError {
        C3dError::BadParameter {
            reason,
            path: self.path.to_path_buf(),
        }
    }

    fn decode(&self) -> Result<C3dFile, C3dError> {
        let key = self.u8_at(1, "header")?;
        if key != C3D_KEY {
            return Err(C3dError::NotC3d {
                section: "header",
                found: key,
                path: self.path.to_path_buf(),
            });
        }
        let parameter_block = self.u8_at(0, "header")?;
        if parameter_block == 0 {
            return Err(self.bad_header("the parameter section block number is 0".to_string()));
        }
        let param_start = (usize::from(parameter_block) - 1) * BLOCK_BYTES;
        // Read the processor type first: it decides how the header's floats are read.
        let code = self.u8_at(param_start + 3, "parameter section header")?;
        let processor = match code {
            PROCESSOR_INTEL => ProcessorType::Intel,
            PROCESSOR_DEC => ProcessorType::Dec,
            PROCESSOR_MIPS => {
                return Err(C3dError::UnsupportedProcessor {
                    code,
                    name: "MIPS/SGI big-endian",
                    path: self.path.to_path_buf(),
                })
            }
            _ => {
                return Err(C3dError::UnsupportedProcessor {
                    code,
                    name: "unknown",
                    path: self.path.to_path_buf(),
                })
            }
        };
        self.slice(0, BLOCK_BYTES, "header")?;
        let header = self.header(processor, parameter_block)?;
        let parameters = self.parameters(param_start, processor)?;
        self.assemble(processor, header, parameters)
    }

    fn header(&self, processor: ProcessorType, parameter_block: u8) -> Result<Header, C3dError> {
        let w = |word: usize| self.u16_at(2 * (word - 1), "header");
        let f = |word: usize| self.f32_at(2 * (word - 1), processor, "header");
        let event_count = usize::from(w(151)?).min(HEADER_EVENT_SLOTS);
        let mut events = Vec::with_capacity(event_count);
        for i in 0..event_count {
            let time_s = f64::from(f(153 + 2 * i)?);
            let displayed = self.u8_at(2 * 188 + i, "header")? != 0;
            let label = self.slice(2 * 198 + 4 * i, 4, "header")?;
            events.push(HeaderEvent {
                label: String::from_utf8_lossy(label)
                    .trim_end_matches([' ', '\0'])
                    .to_string(),
                time_s,
                displayed,
            });
        }
        Ok(Header {
            parameter_block,
            point_count: w(2)?,
            analog_values_per_frame: w(3)?,
            first_frame_raw: w(4)?,
            last_frame_raw: w(5)?,
            max_interpolation_gap: w(6)?,
            scale: f(7)?,
            data_block: w(9)?,
            analog_samples_per_frame: w(10)?,
            frame_rate_hz: f(11)?,
            events,
        })
    }

    fn parameters(
        &self,
        param_start: usize,
        processor: ProcessorType,
    ) -> Result<Parameters, C3dError> {
        let key = self.u8_at(param_start + 1, "parameter section header")?;
        // Byte 2 of the parameter section should be 0x50 but several writers store other
        // values there (Vicon Workstation: 2); it is reported, not refused.
        let key_ok = key == C3D_KEY;
        let block_count = usize::from(self.u8_at(param_start + 2, "parameter section header")?);
        // The declared block count bounds the section; a wrong count is common, so the end of
        // the file is the hard limit.
        let declared_end = param_start + block_count.max(1) * BLOCK_BYTES;
        let end = declared_end.min(self.bytes.len());

        // (group id, group) and (group id, parameter), resolved after the walk because a
        // parameter may come before its group.
        // Ids widened to i16: −(−128) does not fit an i8.
        let mut groups: Vec<(i16, Group)> = Vec::new();
        let mut orphans: Vec<(i16, Parameter)> = Vec::new();
        let mut pos = param_start + 4;
        loop {
            if pos + 2 > end {
                break;
            }
            let name_len_raw = self.bytes[pos] as i8;
            let id = i16::from(self.bytes[pos + 1] as i8);
            if name_len_raw == 0 || id == 0 {
                break;
            }
            let name_len = usize::from(name_len_raw.unsigned_abs());
            let name_bytes = self.slice(pos + 2, name_len, "parameter name")?;
            let name = String::from_utf8_lossy(name_bytes).trim().to_string();
            let offset_pos = pos + 2 + name_len;
            let next_offset = self.u16_at(offset_pos, "parameter record")? as i16;
            let body = offset_pos + 2;
            if id < 0 {
                let (description, _) = self.description(body)?;
                match groups.iter_mut().find(|(gid, _)| *gid == -id) {
                    Some((_, g)) => {
                        g.name = name;
                        g.description = description;
                    }
                    None => groups.push((
                        -id,
                        Group {
                            name,
                            description,
                            parameters: Vec::new(),
                        },
                    )),
                }
            } else {
                let parameter = self.parameter(name, body, end, processor)?;
                orphans.push((id, parameter));
            }
            if next_offset <= 0 {
                break;
            }
            let next = offset_pos + next_offset as usize;
            if next <= pos {
                break;
            }
            pos = next;
        }
        for (id, parameter) in orphans {
            match groups.iter_mut().find(|(gid, _)| *gid == id) {
                Some((_, g)) => g.parameters.push(parameter),
                None => groups.push((
                    id,
                    Group {
                        name: format!("GROUP{id}"),
                        description: String::new(),
                        parameters: vec![parameter],
                    },
                )),
            }
        }
        Ok(Parameters {
            groups: groups.into_iter().map(|(_, g)| g).collect(),
            key_ok,
        })
    }

    /// A description (length byte + text) at `offset`; returns it and the offset after it.
    fn description(&self, offset: usize) -> Result<(String, usize), C3dError> {
        let len = usize::from(self.u8_at(offset, "parameter description")?);
        let text = self.slice(offset + 1, len, "parameter description")?;
        Ok((
            String::from_utf8_lossy(text).trim_end().to_string(),
            offset + 1 + len,
        ))
    }

    fn parameter(
        &self,
        name: String,
        body: usize,
        section_end: usize,
        processor: ProcessorType,
    ) -> Result<Parameter, C3dError> {
        let kind = self.u8_at(body, "parameter type")? as i8;
        let dim_count = usize::from(self.u8_at(body + 1, "parameter dimensions")?);
        let dims_bytes = self.slice(body + 2, dim_count, "parameter dimensions")?;
        let dims: Vec<usize> = dims_bytes.iter().map(|&d| usize::from(d)).collect();
        let count = dims
            .iter()
            .try_fold(1usize, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| {
                self.bad_parameter(format!(
                    "parameter {name:?} has dimensions {dims:?} too large"
                ))
            })?;
        let elem = match kind {
            -1 | 1 => 1,
            2 => 2,
            4 => 4,
            other => {
                return Err(self.bad_parameter(format!(
                    "parameter {name:?} has type {other}, expected -1, 1, 2 or 4"
                )))
            }
        };
        let data_start = body + 2 + dim_count;
        let data_len = count.saturating_mul(elem);
        if data_start.saturating_add(data_len) > section_end {
            return Err(self.bad_parameter(format!(
                "parameter {name:?} declares {data_len} bytes of data past the end of the section"
            )));
        }
        let raw = self.slice(data_start, data_len, "parameter data")?;
        let data = match kind {
            -1 => ParamData::Char(raw.to_vec()),
            1 => ParamData::Byte(raw.to_vec()),
            2 => ParamData::Int16(
                raw.chunks_exact(2)
                    .map(|b| i16::from_le_bytes([b[0], b[1]]))
                    .collect(),
            ),
            _ => ParamData::Float(
                raw.chunks_exact(4)
                    .map(|b| f32_from(processor, [b[0], b[1], b[2], b[3]]))
                    .collect(),
            ),
        };
        // A missing description at the very end of the section is tolerated.
        let description = self
            .description(data_start + data_len)
            .map(|(d, _)| d)
            .unwrap_or_default();
        Ok(Parameter {
            name,
            description,
            dims,
            data,
        })
    }

    fn assemble(
        &self,
        processor: ProcessorType,
        header: Header,
        parameters: Parameters,
    ) -> Result<C3dFile, C3dError> {
        let mut warnings = Vec::new();

        // Rate: the header's, or POINT:RATE when the header has none.
        let mut point_rate_hz = f64::from(header.frame_rate_hz);
        if !(point_rate_hz.is_finite() && point_rate_hz > 0.0) {
            match parameters.number("POINT", "RATE") {
                Some(r) if r.is_finite() && r > 0.0 => point_rate_hz = r,
                _ => {
                    return Err(self.bad_header(format!(
                        "the point rate is {} Hz and POINT:RATE gives none",
                        header.frame_rate_hz
                    )))
                }
            }
        }

        // Frames: header first/last (1-based; some writers put 0-based), with the TRIAL
        // fields or POINT:FRAMES taking over when the header's 16 bits overflowed.
        let mut first = u32::from(header.first_frame_raw);
        let mut last = u32::from(header.last_frame_raw);
        let one_based = first != 0;
        if one_based {
            first -= 1;
            last = last.saturating_sub(1);
        }
        let mut frame_count = if header.last_frame_raw == 0 && header.first_frame_raw == 0 {
            0
        } else {
            (last + 1).saturating_sub(first) as usize
        };
        if header.last_frame_raw == u16::MAX {
            let trial = |n: &str| {
                let v = parameters.get("TRIAL", n)?.unsigned();
                Some(v.first().copied()? | v.get(1).copied().unwrap_or(0) << 16)
            };
            if let (Some(start), Some(end)) =
                (trial("ACTUAL_START_FIELD"), trial("ACTUAL_END_FIELD"))
            {
                if end >= start {
                    frame_count = (end - start + 1) as usize;
                    first = start.saturating_sub(1);
                }
            } else if let Some(n) = parameters.number("POINT", "LONG_FRAMES") {
                frame_count = n.max(0.0) as usize;
            } else if let Some(&n) = parameters
                .get("POINT", "FRAMES")
                .map(Parameter::unsigned)
                .as_ref()
                .and_then(|v| v.first())
            {
                frame_count = n as usize;
            }
        }

        // Points.
        let point_count = usize::from(header.point_count);
        let mut labels = parameters.strings_continued("POINT", "LABELS");
        if labels.len() != point_count && point_count > 0 {
            warnings.push(format!(
                "POINT:LABELS has {} labels for {} points",
                labels.len(),
                point_count
            ));
        }
        labels.resize(point_count, String::new());
        let point_units = parameters.string("POINT", "UNITS");
        if point_units.is_none() && point_count > 0 {
            warnings.push("POINT:UNITS is missing; units unknown".to_string());
        }
        let scale = match parameters.number("POINT", "SCALE") {
            Some(s) if s.is_finite() && s != 0.0 => s,
            _ => {
                if point_count > 0 {
                    warnings.push("POINT:SCALE is missing; the header's scale is used".into());
                }
                f64::from(header.scale)
            }
        };
        if !scale.is_finite() {
            return Err(self.bad_header(format!("the point scale is {scale}")));
        }
        let float_format = scale < 0.0;
        let value_bytes = if float_format { 4 } else { 2 };

        // Analog.
        let samples_per_frame = usize::from(header.analog_samples_per_frame);
        let analog_values = usize::from(header.analog_values_per_frame);
        let channels = analog_values.checked_div(samples_per_frame).unwrap_or(0);
        let analog_values = channels * samples_per_frame;

        // Data layout and size check before any allocation.
        let data_block = match usize::from(header.data_block) {
            0 => parameters
                .number("POINT", "DATA_START")
                .unwrap_or(0.0)
                .max(0.0) as usize,
            b => b,
        };
        if data_block == 0 && frame_count > 0 {
            return Err(self.bad_header("the data section block number is 0".to_string()));
        }
        let data_start = data_block.saturating_sub(1).saturating_mul(BLOCK_BYTES);
        let frame_bytes = (point_count * 4 + analog_values) * value_bytes;
        let data_bytes = frame_bytes
            .checked_mul(frame_count)
            .ok_or_else(|| self.bad_header(format!("{frame_count} frames overflow")))?;
        let data_end = data_start.saturating_add(data_bytes);
        if data_end > self.bytes.len() {
            return Err(self.truncated(
                &format!("data section ({frame_count} frames of {frame_bytes} bytes)"),
                data_end,
            ));
        }

        let analog_scale = analog_scaling(&parameters, channels);
        let analog_unsigned = parameters
            .string("ANALOG", "FORMAT")
            .is_some_and(|f| f.eq_ignore_ascii_case("UNSIGNED"));
        let abs_scale = scale.abs();
        let mut points = Vec::with_capacity(frame_count * point_count);
        let mut analog = Vec::with_capacity(frame_count * analog_values);
        let data = &self.bytes[data_start..data_end];
        let read_value = |b: &[u8]| -> f64 {
            if float_format {
                f64::from(f32_from(processor, [b[0], b[1], b[2], b[3]]))
            } else {
                f64::from(i16::from_le_bytes([b[0], b[1]]))
            }
        };
        for frame in data.chunks_exact(frame_bytes.max(1)).take(frame_count) {
            let (point_part, analog_part) = frame.split_at(point_count * 4 * value_bytes);
            for p in point_part.chunks_exact(4 * value_bytes) {
                let x = read_value(&p[..value_bytes]);
                let y = read_value(&p[value_bytes..2 * value_bytes]);
                let z = read_value(&p[2 * value_bytes..3 * value_bytes]);
                let w = &p[3 * value_bytes..];
                // The 4th word: sign = missing flag; residual in the low byte (integer) or in
                // the residual 16-bit word (float) times |scale|.
                let (missing, residual) = if float_format {
                    // Intel: camera mask word then residual word; DEC: the reverse.
                    let residual = match processor {
                        ProcessorType::Intel => i16::from_le_bytes([w[2], w[3]]),
                        ProcessorType::Dec => i16::from_le_bytes([w[0], w[1]]),
                    };
                    (residual < 0, f64::from(residual) * abs_scale)
                } else {
                    let word = i16::from_le_bytes([w[0], w[1]]);
                    (word < 0, f64::from(word & 0xff) * abs_scale)
                };
                let scale_xyz = if float_format { 1.0 } else { abs_scale };
                let position = [x * scale_xyz, y * scale_xyz, z * scale_xyz];
                let finite = position.iter().all(|v| v.is_finite());
                // Several writers (Vicon Workstation, Codamotion) store gaps as exact zeros
                // with a non-negative residual word.
                let zero = position == [0.0; 3];
                points.push(
                    (!missing && finite && !zero).then_some(PointSample { position, residual }),
                );
            }
            for (i, v) in analog_part.chunks_exact(value_bytes).enumerate() {
                let mut raw = read_value(v);
                if analog_unsigned && !float_format {
                    raw = f64::from(u16::from_le_bytes([v[0], v[1]]));
                }
                let (offset, gain) = analog_scale[i % channels.max(1)];
                analog.push((raw - offset) * gain);
            }
        }

        if let Some(used) = parameters.get("ANALOG", "USED").map(Parameter::unsigned) {
            if used.first().is_some_and(|&u| u as usize != channels) {
                warnings.push(format!(
                    "ANALOG:USED is {} but the header stores {channels} channels per frame; the header's layout is read",
                    used[0]
                ));
            }
        }
        // ANALOG:RATE when given (what other readers report), else the header's layout.
        let layout_rate_hz = if channels == 0 {
            0.0
        } else {
            point_rate_hz * samples_per_frame as f64
        };
        let analog_rate_hz = match parameters.number("ANALOG", "RATE") {
            Some(r) if r.is_finite() && r >= 0.0 => {
                if channels > 0 && (r - layout_rate_hz).abs() > 1e-3 {
                    warnings.push(format!(
                        "ANALOG:RATE is {r} Hz but the header stores {samples_per_frame} samples per frame ({layout_rate_hz} Hz)"
                    ));
                }
                r
            }
            _ => layout_rate_hz,
        };
        let mut analog_labels = parameters.strings_continued("ANALOG", "LABELS");
        analog_labels.resize(channels, String::new());
        let analog_units = parameters.strings_continued("ANALOG", "UNITS");

        let events = events(&parameters, point_rate_hz, first);

        Ok(C3dFile {
            processor,
            header,
            parameters,
            point_rate_hz,
            first_frame: first,
            frame_count,
            labels,
            point_units,
            points,
            analog_rate_hz,
            analog_labels,
            analog_units,
            analog_samples_per_frame: samples_per_frame,
            analog,
            events,
            data_section: data_start..data_end,
            warnings,
        })
    }
}

fn f32_from(processor: ProcessorType, b: [u8; 4]) -> f32 {
    match processor {
        ProcessorType::Intel => f32::from_le_bytes(b),
        ProcessorType::Dec => f32_from_dec(b),
    }
}

/// Per channel `(offset, scale × gen_scale)`; missing entries default to offset 0, scale 1.
fn analog_scaling(parameters: &Parameters, channels: usize) -> Vec<(f64, f64)> {
    let gen_scale = parameters
        .number("ANALOG", "GEN_SCALE")
        .filter(|g| g.is_finite())
        .unwrap_or(1.0);
    let scales = parameters
        .get("ANALOG", "SCALE")
        .map(Parameter::numbers)
        .unwrap_or_default();
    let offsets = match parameters.get("ANALOG", "OFFSET") {
        Some(p) => p.numbers(),
        None => Vec::new(),
    };
    (0..channels)
        .map(|c| {
            let scale = scales.get(c).copied().unwrap_or(1.0);
            let offset = offsets.get(c).copied().unwrap_or(0.0);
            (offset, scale * gen_scale)
        })
        .collect()
}

/// The `EVENT` group's events; `TIMES` holds (minutes, seconds) per event.
fn events(parameters: &Parameters, rate_hz: f64, first_frame: u32) -> Vec<C3dEvent> {
    let Some(times) = parameters.get("EVENT", "TIMES") else {
        return Vec::new();
    };
    let times = times.numbers();
    let labels = parameters.strings("EVENT", "LABELS");
    let contexts = parameters.strings("EVENT", "CONTEXTS");
    let used = parameters
        .get("EVENT", "USED")
        .and_then(|p| p.unsigned().first().copied())
        .map_or(times.len() / 2, |u| u as usize)
        .min(times.len() / 2);
    (0..used)
        .map(|i| {
            let time_s = times[2 * i] * 60.0 + times[2 * i + 1];
            let frame = (time_s * rate_hz).round();
            let frame_index = if frame.is_finite() {
                frame.clamp(-1e15, 1e15) as i64 - i64::from(first_frame)
            } else {
                i64::MIN
            };
            C3dEvent {
                label: labels.get(i).cloned().unwrap_or_default(),
                context: contexts.get(i).cloned().unwrap_or_default(),
                time_s,
                frame_index,
            }
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Builds a tiny Intel C3D file in memory: `frames` of `points` (integer or float format),
    /// with a POINT and an EVENT group.
    pub(crate) fn synthetic_c3d(float_format: bool, missing_at: Option<(usize, usize)>) -> Vec<u8> {
        let points = 2usize;
        let frames = 3usize;
        let scale: f32 = if float_format { -0.1 } else { 0.1 };
        let mut file = vec![0u8; 3 * BLOCK_BYTES];
        file[0] = 2;
        file[1] = C3D_KEY;
        let put16 = |f: &mut Vec<u8>, off: usize, v: u16| {
            f[off..off + 2].copy_from_slice(&v.to_le_bytes());
        };
        let putf = |f: &mut Vec<u8>, off: usize, v: f32| {
            f[off..off + 4].copy_from_slice(&v.to_le_bytes());
        };
        put16(&mut file, 2, points as u16);
        put16(&mut file, 4, 0);
        put16(&mut file, 6, 11); // first frame 11 (1-based) → 10 0-based
        put16(&mut file, 8, 13);
        putf(&mut file, 12, scale);
        put16(&mut file, 16, 3); // data at block 3
        put16(&mut file, 18, 0);
        putf(&mut file, 20, 100.0);

        // Parameter section at block 2.
        let p = BLOCK_BYTES;
        file[p + 1] = C3D_KEY;
        file[p + 2] = 1;
        file[p + 3] = PROCESSOR_INTEL;
        let mut rec = Vec::new();
        let group = |rec: &mut Vec<u8>, id: i8, name: &str| {
            rec.push(name.len() as u8);
            rec.push((-id) as u8);
            rec.extend_from_slice(name.as_bytes());
            rec.extend_from_slice(&3i16.to_le_bytes());
            rec.push(0);
        };
        let param = |rec: &mut Vec<u8>, id: i8, name: &str, kind: i8, dims: &[u8], data: &[u8]| {
            rec.push(name.len() as u8);
            rec.push(id as u8);
            rec.extend_from_slice(name.as_bytes());
            let len = 2 + 1 + 1 + dims.len() + data.len() + 1;
            rec.extend_from_slice(&(len as i16).to_le_bytes());
            rec.push(kind as u8);
            rec.push(dims.len() as u8);
            rec.extend_from_slice(dims);
            rec.extend_from_slice(data);
            rec.push(0);
        };
        group(&mut rec, 1, "POINT");
        param(&mut rec, 1, "LABELS", -1, &[4, 2], b"RKNEM:RA");
        param(&mut rec, 1, "UNITS", -1, &[2], b"mm");
        param(&mut rec, 1, "SCALE", 4, &[], &scale.to_le_bytes());
        group(&mut rec, 2, "EVENT");
        let mut times = Vec::new();
        for v in [0.0f32, 0.11, 1.0, 0.5] {
            times.extend_from_slice(&v.to_le_bytes());
        }
        param(&mut rec, 2, "TIMES", 4, &[2, 2], &times);
        param(
            &mut rec,
            2,
            "LABELS",
            -1,
            &[11, 2],
            b"Foot StrikeFoot Off   ",
        );
        param(&mut rec, 2, "CONTEXTS", -1, &[5, 2], b"RightLeft ");
        param(&mut rec, 2, "USED", 2, &[], &2i16.to_le_bytes());
        // Terminate.
        rec.extend_from_slice(&[0, 0]);
        file[p + 4..p + 4 + rec.len()].copy_from_slice(&rec);

        // Data: point i in frame f at (f*10 + i, 2, -3) mm, residual 1.0 mm.
        let d = 2 * BLOCK_BYTES;
        let mut off = d;
        for f in 0..frames {
            for i in 0..points {
                let xyz = [(f * 10 + i) as f32, 2.0, -3.0];
                let missing = missing_at == Some((f, i));
                if float_format {
                    for v in xyz {
                        putf(&mut file, off, v);
                        off += 4;
                    }
                    let res: i16 = if missing { -1 } else { 10 };
                    put16(&mut file, off, 0);
                    put16(&mut file, off + 2, res as u16);
                    off += 4;
                } else {
                    for v in xyz {
                        put16(&mut file, off, ((v / scale).round() as i16) as u16);
                        off += 2;
                    }
                    let word: i16 = if missing { -1 } else { 10 };
                    put16(&mut file, off, word as u16);
                    off += 2;
                }
            }
        }
        file
    }

    #[test]
    fn dec_float_known_values() {
        // VAX F 1.0 = 0x4080 0000 stored as words [0x4080, 0x0000] little-endian.
        assert_eq!(f32_from_dec([0x80, 0x40, 0x00, 0x00]), 1.0);
        // −2.5 = −0.625 × 2^2: exponent 130 → 0xC120 0000.
        assert_eq!(f32_from_dec([0x20, 0xC1, 0x00, 0x00]), -2.5);
        // 0.1 = 0x3ECC CCCD in VAX F.
        let v = f32_from_dec([0xCC, 0x3E, 0xCD, 0xCC]);
        assert!((v - 0.1).abs() < 1e-7, "{v}");
        assert_eq!(f32_from_dec([0, 0, 0, 0]), 0.0);
    }

    #[test]
    fn reads_synthetic_integer_and_float_files() {
        for float_format in [false, true] {
            let bytes = synthetic_c3d(float_format, Some((1, 0)));
            let c3d = C3dFile::from_bytes(&bytes).expect("synthetic file loads");
            assert_eq!(c3d.frame_count, 3);
            assert_eq!(c3d.first_frame, 10);
            assert_eq!(c3d.point_rate_hz, 100.0);
            assert_eq!(c3d.labels, ["RKNE", "M:RA"]);
            assert_eq!(c3d.point_units.as_deref(), Some("mm"));
            let s = c3d.point(2, 1).expect("present");
            assert!((s.position[0] - 21.0).abs() < 1e-4);
            assert!((s.position[2] + 3.0).abs() < 1e-4);
            assert!((s.residual - 1.0).abs() < 1e-6);
            assert_eq!(c3d.point(1, 0), None, "missing flag → None");
            assert!(c3d.point(0, 0).is_some());
            assert_eq!(c3d.point_index("RA"), Some(1));
            assert_eq!(c3d.point_index("rkne"), Some(0));
            assert_eq!(c3d.events.len(), 2);
            let e = &c3d.events[0];
            assert_eq!(
                (e.label.as_str(), e.context.as_str()),
                ("Foot Strike", "Right")
            );
            // 0.11 s × 100 Hz = frame 11 of the capture; the first stored is 10 → index 1.
            assert_eq!(e.frame_index, 1);
            let e = &c3d.events[1];
            assert!((e.time_s - 60.5).abs() < 1e-6, "minutes row counts 60 s");
            assert_eq!(e.context, "Left");
        }
    }

    #[test]
    fn mips_is_refused_clearly() {
        let mut bytes = synthetic_c3d(false, None);
        bytes[BLOCK_BYTES + 3] = PROCESSOR_MIPS;
        let err = C3dFile::from_bytes(&bytes).expect_err("MIPS refused");
        assert!(matches!(
            err,
            C3dError::UnsupportedProcessor { code: 86, .. }
        ));
        assert!(err.to_string().contains("MIPS"));
    }

    #[test]
    fn every_prefix_of_a_synthetic_file_errs_without_panic() {
        let bytes = synthetic_c3d(true, None);
        // The data ends 96 bytes into block 3 (3 frames × 2 points × 16 bytes).
        let data_end = 2 * BLOCK_BYTES + 96;
        for len in 0..data_end {
            assert!(
                C3dFile::from_bytes(&bytes[..len]).is_err(),
                "prefix of {len} bytes should not load"
            );
        }
        let full = C3dFile::from_bytes(&bytes).expect("loads");
        let exact = C3dFile::from_bytes(&bytes[..data_end]).expect("loads without padding");
        assert_eq!(full.points, exact.points);
    }

    #[test]
    fn group_id_minus_128_is_not_a_panic() {
        // Found by cargo-fuzz: −(−128) overflowed an i8 group id.
        let mut bytes = synthetic_c3d(false, None);
        bytes[BLOCK_BYTES + 4 + 1] = 0x80;
        let c3d = C3dFile::from_bytes(&bytes).expect("still decodable");
        assert!(c3d.parameters.group("POINT").is_some());
        assert!(
            c3d.parameters.group("GROUP1").is_some(),
            "its parameters are kept apart"
        );
    }

    #[test]
    fn strip_prefix_removes_subject() {
        assert_eq!(strip_prefix("Matt:RKneeAngles"), "RKneeAngles");
        assert_eq!(strip_prefix("RKNE"), "RKNE");
    }
}
