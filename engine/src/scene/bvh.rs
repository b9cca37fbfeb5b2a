//! Biovision Hierarchy (`.bvh`) motion import.
//!
//! Enters: the text of a BVH file (`HIERARCHY` with `ROOT` / `JOINT` / `End Site`,
//! `OFFSET` and `CHANNELS`, then `MOTION` with `Frames:`, `Frame Time:` and one row of
//! channel values per frame). Leaves: a [`BvhMotion`] — the joint hierarchy as a
//! [`Skeleton`] in file units (rest translation = `OFFSET`, rest rotation = identity,
//! since the BVH rest pose is all-zero rotations), the channel layout per joint, the raw
//! frame rows and the end-site offsets — which converts to a [`Clip`]
//! ([`BvhMotion::to_clip`]) and a metric skeleton ([`BvhMotion::skeleton_scaled`]),
//! with [`BvhMotion::guess_unit_scale`] for the metres-per-file-unit factor.
//!
//! Semantics:
//! - a joint's local rotation in a frame is the product of its elementary rotations in
//!   the order its channels are listed (`Zrotation Xrotation Yrotation` →
//!   `R = Rz · Rx · Ry`, degrees, right-handed, acting on column vectors);
//! - position channels set the joint's local translation, replacing the matching
//!   component of `OFFSET` (standard for roots; used as-is on non-root joints too);
//!   axes without a position channel keep their `OFFSET` component;
//! - frame `i` is keyed at `i * frame_time_s`; frame 0 is often a T-pose in CMU files.
//!
//! The parser accepts LF or CRLF (mixed) lines, tabs, any channel order and any subset
//! of the six channels on any joint, several `ROOT`s (each becomes a skeleton root),
//! case-insensitive keywords, and numbers such as `.0083333`, `-.5`, `1e-3`, `1.E+2`,
//! `+3`. Malformed input returns [`EngineError::Import`] naming the line; it never
//! panics.
use crate::error::{EngineError, Result};
use crate::rig::{Clip, Interpolation, Skeleton, Track, TrackValues, Transform};
use glam::{DQuat, Quat, Vec3};

/// Most joints a file may declare.
pub const MAX_JOINTS: usize = 1024;
/// Most frames a file may declare.
pub const MAX_FRAMES: usize = 1_000_000;
/// Most values (frames × channels) in one file.
pub const MAX_FRAME_VALUES: usize = 50_000_000;
/// Longest joint name, bytes.
pub const MAX_NAME_BYTES: usize = 128;
/// Metres per CMU mocap length unit: `(1 / 0.45) inch` (CMU FAQ), ≈ 5.64 cm.
pub const CMU_UNIT_M: f32 = 0.0254 / 0.45;

/// One BVH channel: a translation or an elementary rotation (degrees) about an axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    /// Parses a channel name, case-insensitively (`Xrotation`, `XROTATION`, …).
    pub fn parse(name: &str) -> Option<Channel> {
        const ALL: [(&str, Channel); 6] = [
            ("xposition", Channel::Xposition),
            ("yposition", Channel::Yposition),
            ("zposition", Channel::Zposition),
            ("xrotation", Channel::Xrotation),
            ("yrotation", Channel::Yrotation),
            ("zrotation", Channel::Zrotation),
        ];
        ALL.iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|&(_, c)| c)
    }

    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }

    pub fn is_position(self) -> bool {
        !self.is_rotation()
    }

    /// 0, 1, 2 for X, Y, Z.
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }
}

/// A parsed BVH file, in file units.
#[derive(Clone, Debug)]
pub struct BvhMotion {
    /// Joints in file order (parents first); rest translation = `OFFSET` in file units,
    /// rest rotation identity, scale one.
    pub skeleton: Skeleton,
    /// The channels of each joint, in file order (empty for joints without `CHANNELS`).
    pub channels: Vec<Vec<Channel>>,
    /// Seconds per frame (> 0).
    pub frame_time_s: f32,
    /// One row per frame: every joint's channel values, joints in order (finite).
    pub frames: Vec<Vec<f32>>,
    /// `End Site` offsets (file units) with the joint they hang from.
    pub end_sites: Vec<(usize, Vec3)>,
}

impl BvhMotion {
    /// Number of channel values in one frame row.
    pub fn channel_count(&self) -> usize {
        self.channels.iter().map(Vec::len).sum()
    }

    /// `(frames − 1) · frame_time_s`; 0 with fewer than two frames.
    pub fn duration_s(&self) -> f32 {
        self.frames.len().saturating_sub(1) as f32 * self.frame_time_s
    }

    /// The skeleton with rest translations `OFFSET · unit_scale` (metres when
    /// `unit_scale` is [`BvhMotion::guess_unit_scale`]).
    pub fn skeleton_scaled(&self, unit_scale: f32) -> Skeleton {
        let mut s = self.skeleton.clone();
        for t in &mut s.rest {
            t.translation *= unit_scale;
        }
        s
    }

    /// Local transform of every joint in `frame`, translations scaled by `unit_scale`;
    /// joints without channels keep their (scaled) rest transform.
    ///
    /// # Panics
    /// When `frame >= self.frames.len()`.
    pub fn frame_locals(&self, frame: usize, unit_scale: f32) -> Vec<Transform> {
        let row = &self.frames[frame];
        let mut start = 0;
        (0..self.skeleton.len())
            .map(|j| {
                let (translation, rotation) = self.joint_in_row(j, row, start);
                start += self.channels[j].len();
                Transform {
                    translation: translation * unit_scale,
                    rotation,
                    scale: Vec3::ONE,
                }
            })
            .collect()
    }

    /// The clip `name`: frame `i` keyed at `i · frame_time_s` (linear), one Rotation
    /// track per joint with rotation channels and one Translation track (scaled by
    /// `unit_scale`) per joint with position channels. Consecutive rotation keys are kept
    /// in one quaternion hemisphere. A file with no frames gives a clip without tracks.
    pub fn to_clip(&self, name: &str, unit_scale: f32) -> Clip {
        let mut tracks = Vec::new();
        if !self.frames.is_empty() {
            let times: Vec<f32> = (0..self.frames.len())
                .map(|i| i as f32 * self.frame_time_s)
                .collect();
            let mut start = 0;
            for (j, chans) in self.channels.iter().enumerate() {
                let has_pos = chans.iter().any(|c| c.is_position());
                let has_rot = chans.iter().any(|c| c.is_rotation());
                if has_pos || has_rot {
                    let mut translations = Vec::with_capacity(self.frames.len());
                    let mut rotations: Vec<Quat> = Vec::with_capacity(self.frames.len());
                    for row in &self.frames {
                        let (t, mut q) = self.joint_in_row(j, row, start);
                        translations.push(t * unit_scale);
                        if let Some(prev) = rotations.last() {
                            if prev.dot(q) < 0.0 {
                                q = -q;
                            }
                        }
                        rotations.push(q);
                    }
                    if has_pos {
                        tracks.push(Track {
                            joint: j,
                            times: times.clone(),
                            values: TrackValues::Translation(translations),
                            interpolation: Interpolation::Linear,
                        });
                    }
                    if has_rot {
                        tracks.push(Track {
                            joint: j,
                            times: times.clone(),
                            values: TrackValues::Rotation(rotations),
                            interpolation: Interpolation::Linear,
                        });
                    }
                }
                start += chans.len();
            }
        }
        Clip {
            name: name.to_string(),
            duration: self.duration_s(),
            tracks,
        }
    }

    /// Standing height of the rest pose (all rotations zero) in file units: the extent
    /// of joint origins and end sites along +Y (the BVH up axis). When the Y extent is
    /// under half the largest extent (a Z-up or lying file), the largest extent is used.
    pub fn rest_height(&self) -> f32 {
        let n = self.skeleton.len();
        let mut pos: Vec<Vec3> = Vec::with_capacity(n);
        for j in 0..n {
            let local = self.skeleton.rest[j].translation;
            let p = match self.skeleton.parents[j] {
                Some(p) if p < j => pos[p] + local,
                _ => local,
            };
            pos.push(p);
        }
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        let ends = self
            .end_sites
            .iter()
            .filter(|(j, _)| *j < n)
            .map(|&(j, off)| pos[j] + off);
        for p in pos.iter().copied().chain(ends) {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        if n == 0 {
            return 0.0;
        }
        let extent = hi - lo;
        let max = extent.max_element();
        if extent.y >= 0.5 * max {
            extent.y
        } else {
            max
        }
    }

    /// Metres per file unit, from the rest-pose height `h` ([`BvhMotion::rest_height`],
    /// file units). Joint-based heights run ~10–20 % under the person's real height (the
    /// head end site stops short of the crown; CMU rest poses splay the legs ~20°), so
    /// the bands are generous and far apart:
    ///
    /// | `h` | unit | scale |
    /// |---|---|---|
    /// | 1.0–2.5 | metres | 1.0 |
    /// | 20–45 | CMU mocap units (a person ≈ 24–30 units tall) | [`CMU_UNIT_M`] ≈ 0.0564 |
    /// | 100–250 | centimetres | 0.01 |
    /// | 1000–2500 | millimetres | 0.001 |
    /// | otherwise | unknown | `1.75 / h` (the character stands 1.75 m tall) |
    ///
    /// A degenerate hierarchy (height 0) gives 1.0.
    pub fn guess_unit_scale(&self) -> f32 {
        let h = self.rest_height();
        if !(h.is_finite() && h > 0.0) || (1.0..=2.5).contains(&h) {
            1.0
        } else if (20.0..=45.0).contains(&h) {
            CMU_UNIT_M
        } else if (100.0..=250.0).contains(&h) {
            0.01
        } else if (1000.0..=2500.0).contains(&h) {
            0.001
        } else {
            1.75 / h
        }
    }

    /// Translation (file units) and rotation of joint `j` from its channels, which start
    /// at `row[start]`. Missing values (a row shorter than the layout) read as 0.
    fn joint_in_row(&self, j: usize, row: &[f32], start: usize) -> (Vec3, Quat) {
        let mut t = self.skeleton.rest[j].translation;
        let mut q = DQuat::IDENTITY;
        for (k, c) in self.channels[j].iter().enumerate() {
            let v = row.get(start + k).copied().unwrap_or(0.0);
            if c.is_position() {
                t[c.axis()] = v;
            } else {
                let a = (v as f64).to_radians();
                q *= match c.axis() {
                    0 => DQuat::from_rotation_x(a),
                    1 => DQuat::from_rotation_y(a),
                    _ => DQuat::from_rotation_z(a),
                };
            }
        }
        (t, q.normalize().as_quat())
    }
}

fn err(line: usize, msg: impl std::fmt::Display) -> EngineError {
    EngineError::Import(format!("BVH line {line}: {msg}"))
}

fn parse_number(tok: &str, line: usize, what: &str) -> Result<f32> {
    let v: f32 = tok
        .parse()
        .map_err(|_| err(line, format!("{what}: '{tok}' is not a number")))?;
    if !v.is_finite() {
        return Err(err(
            line,
            format!("{what}: '{tok}' is not a finite number (NaN/inf)"),
        ));
    }
    Ok(v)
}

/// What a block opened by `{` describes.
enum Block {
    Joint(usize),
    EndSite { parent: usize, offset: Option<Vec3> },
}

/// A `ROOT`/`JOINT`/`End Site` header waiting for its `{`.
struct Pending {
    block: Block,
    line: usize,
    what: String,
}

/// Parses a BVH file; see the module docs for what is accepted.
pub fn parse_bvh(text: &str) -> Result<BvhMotion> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split_whitespace().collect::<Vec<&str>>()));
    let mut h = Hierarchy::default();
    let mut motion_line = None;
    let mut last_line = 0;
    'hier: for (no, toks) in lines.by_ref() {
        last_line = no;
        let mut i = 0;
        while i < toks.len() {
            match h.token(no, &toks, i)? {
                Next::At(next) => i = next,
                Next::Motion => {
                    motion_line = Some(no);
                    break 'hier;
                }
            }
        }
    }
    let Some(motion_line) = motion_line else {
        return Err(h.unfinished(last_line + 1));
    };
    let channels: Vec<Vec<Channel>> = h
        .channels
        .into_iter()
        .map(Option::unwrap_or_default)
        .collect();
    let row_len: usize = channels.iter().map(Vec::len).sum();

    let (frames_line, rest) = header_line(
        &mut lines,
        "frames",
        "Frames: <count>",
        err(
            motion_line + 1,
            "missing 'Frames:' after MOTION (truncated file)",
        ),
    )?;
    let frame_count: usize = rest.parse().map_err(|_| {
        err(
            frames_line,
            format!("Frames: '{rest}' is not a frame count"),
        )
    })?;
    if frame_count > MAX_FRAMES {
        return Err(err(
            frames_line,
            format!("Frames: {frame_count} exceeds the limit of {MAX_FRAMES} frames"),
        ));
    }
    if frame_count.saturating_mul(row_len) > MAX_FRAME_VALUES {
        return Err(err(
            frames_line,
            format!(
                "Frames: {frame_count} × {row_len} channels exceeds the limit of {MAX_FRAME_VALUES} values"
            ),
        ));
    }
    let (time_line, rest) = header_line(
        &mut lines,
        "frame time",
        "Frame Time: <seconds>",
        err(frames_line + 1, "missing 'Frame Time:' (truncated file)"),
    )?;
    let frame_time_s: f32 = rest
        .parse()
        .map_err(|_| err(time_line, format!("Frame Time: '{rest}' is not a number")))?;
    if !(frame_time_s.is_finite() && frame_time_s > 0.0) {
        return Err(err(
            time_line,
            format!("Frame Time: {rest} must be a positive finite number of seconds"),
        ));
    }
    let frames = frame_rows(lines, frame_count, frames_line, row_len)?;

    let rest = h
        .offsets
        .into_iter()
        .map(|o| Transform {
            translation: o.unwrap_or(Vec3::ZERO),
            ..Transform::IDENTITY
        })
        .collect();
    Ok(BvhMotion {
        skeleton: Skeleton {
            names: h.names,
            parents: h.parents,
            rest,
        },
        channels,
        frame_time_s,
        frames,
        end_sites: h.end_sites,
    })
}

/// Where the hierarchy reader goes after a token.
enum Next {
    /// On at this token index of the line.
    At(usize),
    /// `MOTION`: the hierarchy is complete.
    Motion,
}

/// The HIERARCHY section as it is read, token by token.
#[derive(Default)]
struct Hierarchy {
    seen_keyword: bool,
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    offsets: Vec<Option<Vec3>>,
    channels: Vec<Option<Vec<Channel>>>,
    end_sites: Vec<(usize, Vec3)>,
    /// The open blocks, innermost last, with the line and header that opened them.
    stack: Vec<(Block, usize, String)>,
    pending: Option<Pending>,
}

/// The index after the run of tokens from `from` that ends at a brace or the line's
/// end.
fn run_end(toks: &[&str], from: usize) -> usize {
    let mut end = from;
    while end < toks.len() && toks[end] != "{" && toks[end] != "}" {
        end += 1;
    }
    end
}

impl Hierarchy {
    /// Reads token `i` of line `no`.
    fn token(&mut self, no: usize, toks: &[&str], i: usize) -> Result<Next> {
        let tok = toks[i];
        if !self.seen_keyword {
            if !tok.eq_ignore_ascii_case("HIERARCHY") {
                return Err(err(
                    no,
                    format!("expected HIERARCHY at the start of the file, found '{tok}'"),
                ));
            }
            self.seen_keyword = true;
            return Ok(Next::At(i + 1));
        }
        if let Some(p) = self.pending.take() {
            if tok == "{" {
                self.stack.push((p.block, p.line, p.what));
                return Ok(Next::At(i + 1));
            }
            return Err(err(
                no,
                format!(
                    "expected '{{' after {} (line {}), found '{tok}'",
                    p.what, p.line
                ),
            ));
        }
        let kw = tok.to_ascii_uppercase();
        let next = match kw.as_str() {
            "{" => {
                return Err(err(
                    no,
                    "unbalanced braces: '{' without ROOT/JOINT/End Site",
                ))
            }
            "}" => {
                match self.stack.pop() {
                    None => return Err(err(no, "unbalanced braces: '}' without matching '{'")),
                    Some((Block::EndSite { parent, offset }, _, _)) => {
                        self.end_sites.push((parent, offset.unwrap_or(Vec3::ZERO)))
                    }
                    Some((Block::Joint(_), _, _)) => {}
                }
                i + 1
            }
            "ROOT" | "JOINT" => self.joint(no, toks, i, kw == "ROOT")?,
            "END" => self.end_site(no, toks, i)?,
            "OFFSET" => self.offset(no, toks, i)?,
            "CHANNELS" => self.channel_list(no, toks, i)?,
            "MOTION" => {
                self.motion(no, toks, i)?;
                return Ok(Next::Motion);
            }
            "HIERARCHY" => return Err(err(no, "second HIERARCHY")),
            _ => return Err(err(no, format!("unexpected '{tok}' in HIERARCHY"))),
        };
        Ok(Next::At(next))
    }

    /// `ROOT name` / `JOINT name`: a new joint, waiting for its `{`.
    fn joint(&mut self, no: usize, toks: &[&str], i: usize, root: bool) -> Result<usize> {
        let tok = toks[i];
        let parent = match self.stack.last() {
            None if root => None,
            Some((Block::Joint(p), _, _)) if !root => Some(*p),
            None => return Err(err(no, "JOINT outside any ROOT")),
            Some((Block::Joint(_), _, _)) => {
                return Err(err(no, "ROOT inside another joint (unbalanced braces?)"))
            }
            Some((Block::EndSite { .. }, _, _)) => {
                return Err(err(no, format!("{tok} inside an End Site")))
            }
        };
        let end = run_end(toks, i + 1);
        if end == i + 1 {
            return Err(err(no, format!("{tok} without a name")));
        }
        if self.names.len() >= MAX_JOINTS {
            return Err(err(no, format!("more than {MAX_JOINTS} joints")));
        }
        let name = toks[i + 1..end].join(" ");
        if name.len() > MAX_NAME_BYTES {
            return Err(err(
                no,
                format!(
                    "a joint name of {} bytes: at most {MAX_NAME_BYTES}",
                    name.len()
                ),
            ));
        }
        let idx = self.names.len();
        self.names.push(name.clone());
        self.parents.push(parent);
        self.offsets.push(None);
        self.channels.push(None);
        self.pending = Some(Pending {
            block: Block::Joint(idx),
            line: no,
            what: format!("{tok} {name}"),
        });
        Ok(end)
    }

    /// `End Site`, waiting for its `{`.
    fn end_site(&mut self, no: usize, toks: &[&str], i: usize) -> Result<usize> {
        if !toks
            .get(i + 1)
            .is_some_and(|t| t.eq_ignore_ascii_case("Site"))
        {
            return Err(err(no, "expected 'End Site'"));
        }
        let parent = match self.stack.last() {
            Some((Block::Joint(p), _, _)) => *p,
            _ => return Err(err(no, "End Site outside a joint")),
        };
        self.pending = Some(Pending {
            block: Block::EndSite {
                parent,
                offset: None,
            },
            line: no,
            what: "End Site".into(),
        });
        Ok(i + 2)
    }

    /// `OFFSET x y z` of the open joint or End Site.
    fn offset(&mut self, no: usize, toks: &[&str], i: usize) -> Result<usize> {
        let mut v = [0.0f32; 3];
        for (k, c) in v.iter_mut().enumerate() {
            let t = toks
                .get(i + 1 + k)
                .filter(|t| **t != "{" && **t != "}")
                .ok_or_else(|| err(no, "OFFSET needs three numbers"))?;
            *c = parse_number(t, no, "OFFSET")?;
        }
        if toks.get(i + 4).is_some_and(|t| *t != "{" && *t != "}") {
            return Err(err(no, "OFFSET has more than three numbers"));
        }
        let slot = match self.stack.last_mut() {
            Some((Block::Joint(j), _, _)) => &mut self.offsets[*j],
            Some((Block::EndSite { offset, .. }, _, _)) => offset,
            None => return Err(err(no, "OFFSET outside a joint")),
        };
        if slot.is_some() {
            return Err(err(no, "second OFFSET in one block"));
        }
        *slot = Some(Vec3::from(v));
        Ok(i + 4)
    }

    /// `CHANNELS n name…` of the open joint.
    fn channel_list(&mut self, no: usize, toks: &[&str], i: usize) -> Result<usize> {
        let j = match self.stack.last() {
            Some((Block::Joint(j), _, _)) => *j,
            _ => return Err(err(no, "CHANNELS outside a joint")),
        };
        let n_tok = toks
            .get(i + 1)
            .ok_or_else(|| err(no, "CHANNELS without a count"))?;
        let n: usize = n_tok
            .parse()
            .map_err(|_| err(no, format!("CHANNELS count '{n_tok}' is not a count")))?;
        let end = run_end(toks, i + 2);
        let listed = &toks[i + 2..end];
        if listed.len() != n {
            return Err(err(
                no,
                format!(
                    "CHANNELS declares {n} channels but lists {} names",
                    listed.len()
                ),
            ));
        }
        let parsed = listed
            .iter()
            .map(|name| {
                Channel::parse(name)
                    .ok_or_else(|| err(no, format!("unknown channel name '{name}'")))
            })
            .collect::<Result<Vec<_>>>()?;
        if self.channels[j].is_some() {
            return Err(err(
                no,
                format!("second CHANNELS for joint '{}'", self.names[j]),
            ));
        }
        self.channels[j] = Some(parsed);
        Ok(end)
    }

    /// `MOTION`: every block must be closed and a joint defined.
    fn motion(&self, no: usize, toks: &[&str], i: usize) -> Result<()> {
        if let Some(p) = &self.pending {
            return Err(err(
                no,
                format!(
                    "MOTION while {} (line {}) has no '{{' block",
                    p.what, p.line
                ),
            ));
        }
        if let Some((_, open_line, what)) = self.stack.last() {
            return Err(err(
                no,
                format!("MOTION while {what} (line {open_line}) is still open: unbalanced braces"),
            ));
        }
        if self.names.is_empty() {
            return Err(err(no, "no ROOT joint before MOTION"));
        }
        if i + 1 < toks.len() {
            return Err(err(
                no,
                format!("unexpected '{}' after MOTION", toks[i + 1]),
            ));
        }
        Ok(())
    }

    /// Why a file that ends before `MOTION` (at line `eof`) is incomplete.
    fn unfinished(&self, eof: usize) -> EngineError {
        if !self.seen_keyword {
            return err(eof, "empty file: no HIERARCHY");
        }
        if let Some(p) = &self.pending {
            return err(
                eof,
                format!(
                    "unexpected end of file after {} (line {}): truncated file",
                    p.what, p.line
                ),
            );
        }
        if let Some((_, open_line, what)) = self.stack.last() {
            return err(
                eof,
                format!("unexpected end of file: {what} (line {open_line}) is not closed (truncated file or unbalanced braces)"),
            );
        }
        if self.names.is_empty() {
            return err(eof, "no ROOT joint");
        }
        err(eof, "missing MOTION section (truncated file?)")
    }
}

/// The next non-empty line, which must be `<label>: <value>` (see [`strip_label`]):
/// its number and the value. `shape` names the expected form in the error; `missing`
/// is the error when the file ends first.
fn header_line<'a>(
    lines: &mut impl Iterator<Item = (usize, Vec<&'a str>)>,
    label: &str,
    shape: &str,
    missing: EngineError,
) -> Result<(usize, String)> {
    for (no, toks) in lines {
        if toks.is_empty() {
            continue;
        }
        let joined = toks.join(" ");
        return match strip_label(&joined, label) {
            Some(rest) => Ok((no, rest.to_owned())),
            None => Err(err(no, format!("expected '{shape}', found '{joined}'"))),
        };
    }
    Err(missing)
}

/// The `frame_count` rows of `row_len` numbers after the header (`Frames:` at
/// `frames_line`).
fn frame_rows<'a>(
    lines: impl Iterator<Item = (usize, Vec<&'a str>)>,
    frame_count: usize,
    frames_line: usize,
    row_len: usize,
) -> Result<Vec<Vec<f32>>> {
    let mut frames: Vec<Vec<f32>> = Vec::with_capacity(frame_count.min(1 << 16));
    for (no, toks) in lines {
        if toks.is_empty() {
            continue;
        }
        if frames.len() == frame_count {
            return Err(err(
                no,
                format!(
                    "more frame rows than 'Frames: {frame_count}' (line {frames_line}) declares"
                ),
            ));
        }
        if toks.len() != row_len {
            return Err(err(
                no,
                format!(
                    "frame {} has {} values, the hierarchy has {row_len} channels",
                    frames.len(),
                    toks.len()
                ),
            ));
        }
        let row = toks
            .iter()
            .map(|t| parse_number(t, no, "frame value"))
            .collect::<Result<Vec<f32>>>()?;
        frames.push(row);
    }
    if row_len == 0 {
        frames.resize(frame_count, Vec::new());
    }
    if frames.len() < frame_count {
        return Err(err(
            frames_line,
            format!(
                "'Frames: {frame_count}' but the file holds only {} frame rows (truncated file?)",
                frames.len()
            ),
        ));
    }
    Ok(frames)
}

/// `"Frames: 12"` with label `"frames"` → `Some("12")` (case-insensitive; the colon may
/// be spaced or missing).
fn strip_label<'a>(line: &'a str, label: &str) -> Option<&'a str> {
    let head = line.get(..label.len())?;
    if !head.eq_ignore_ascii_case(label) {
        return None;
    }
    let rest = line[label.len()..].trim_start();
    let rest = rest.strip_prefix(':').unwrap_or(rest).trim();
    (!rest.is_empty() && !rest.contains(' ')).then_some(rest)
}
