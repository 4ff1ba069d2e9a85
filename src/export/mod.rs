//! A plan in the files riders' devices and trainers read: the cue schedule
//! as a trainer workout by time (ERG in watts, MRC in % of FTP, Zwift's
//! ZWO with the cue texts as text events), as a Garmin FIT workout by
//! distance, the course (GPX with the cues as waypoints; TCX and FIT
//! courses timed at the plan's speeds, the cues as course points), and the
//! intervals as CSV. Pure:
//! a plan's timeline in, bytes out.

mod csv;
mod erg;
mod fit;
mod gpx;
mod tcx;
mod xml;
mod zwo;

use crate::course::Course;
use crate::plan::{Cue, Plan};
use gpx::RoutePoint;
use serde::Deserialize;
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// A file a plan can be exported as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    /// The intervals, one row each.
    Csv,
    /// A trainer workout by time in watts.
    Erg,
    /// A trainer workout by time in % of FTP.
    Mrc,
    /// A Zwift workout: steps in fractions of FTP, the cues as text events.
    Zwo,
    /// A Garmin FIT workout: a step per cue by distance, its target in watts.
    FitWorkout,
    /// The course as a GPX track, the cues as waypoints where they are announced.
    Gpx,
    /// The course as a TCX course timed at the plan's speeds, the cues as course points.
    TcxCourse,
    /// The same as a FIT course.
    FitCourse,
}

impl ExportFormat {
    /// Every format, as `?format=` names them.
    pub const ALL: [ExportFormat; 8] = [
        ExportFormat::Csv,
        ExportFormat::Erg,
        ExportFormat::Mrc,
        ExportFormat::Zwo,
        ExportFormat::FitWorkout,
        ExportFormat::Gpx,
        ExportFormat::TcxCourse,
        ExportFormat::FitCourse,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ExportFormat::Csv => "csv",
            ExportFormat::Erg => "erg",
            ExportFormat::Mrc => "mrc",
            ExportFormat::Zwo => "zwo",
            ExportFormat::FitWorkout => "fit-workout",
            ExportFormat::Gpx => "gpx",
            ExportFormat::TcxCourse => "tcx-course",
            ExportFormat::FitCourse => "fit-course",
        }
    }

    /// The HTTP content type of the file.
    pub fn content_type(self) -> &'static str {
        match self {
            ExportFormat::Csv => "text/csv; charset=utf-8",
            ExportFormat::Erg | ExportFormat::Mrc => "text/plain; charset=utf-8",
            ExportFormat::Zwo => "application/xml",
            ExportFormat::FitWorkout => "application/vnd.ant.fit",
            ExportFormat::Gpx => "application/gpx+xml",
            ExportFormat::TcxCourse => "application/vnd.garmin.tcx+xml",
            ExportFormat::FitCourse => "application/vnd.ant.fit",
        }
    }

    /// The file name extension.
    pub fn extension(self) -> &'static str {
        match self {
            ExportFormat::FitWorkout | ExportFormat::FitCourse => "fit",
            ExportFormat::TcxCourse => "tcx",
            other => other.name(),
        }
    }

    /// Whether the format states power relative to the rider's FTP.
    pub fn needs_ftp(self) -> bool {
        matches!(self, ExportFormat::Mrc | ExportFormat::Zwo)
    }

    /// Whether the file draws the route (and needs the course's positions).
    pub fn needs_route(self) -> bool {
        matches!(self, ExportFormat::Gpx | ExportFormat::TcxCourse | ExportFormat::FitCourse)
    }
}

impl fmt::Display for ExportFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ExportFormat {
    type Err = ExportError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| ExportError::UnknownFormat(s.to_owned()))
    }
}

/// Why a plan could not be exported.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum ExportError {
    #[error("unknown export format {0:?}; use csv, erg, mrc, zwo, fit-workout, gpx, tcx-course or fit-course")]
    UnknownFormat(String),
    /// MRC and ZWO state power in % of FTP: the rider's FTP must be given.
    #[error("{0} states power relative to FTP: give the rider's FTP in watts (ftp_w)")]
    FtpNeeded(ExportFormat),
    #[error("ftp_w must be a power of 50 to 1000 W (got {0})")]
    FtpOutOfRange(f64),
    /// The file draws the route, and the course has no positions (it was
    /// given as segments or a profile).
    #[error("{0} draws the route: the plan's course needs positions (a GPS track), not segments or a profile")]
    RouteNeeded(ExportFormat),
    #[error("the plan has no cues")]
    Empty,
}

/// What an export is given besides the plan.
#[derive(Debug, Clone)]
pub struct ExportOptions<'a> {
    /// The workout's name (a plan id, say).
    pub name: String,
    /// The rider's FTP, W (MRC and ZWO).
    pub ftp_w: Option<f64>,
    /// The plan's course (GPX draws its route).
    pub course: Option<&'a Course>,
}

/// Lowest and highest FTP an export takes, W.
const FTP_RANGE_W: (f64, f64) = (50.0, 1000.0);

/// What an export reads of a plan: its cues, intervals and finish time, as
/// the plan document has them (so a stored plan exports as it was answered).
#[derive(Debug, Clone, Deserialize)]
pub struct Timeline {
    pub(crate) predicted_time_s: f64,
    pub(crate) intervals: Vec<IntervalRow>,
    pub(crate) cues: Vec<Cue>,
}

/// One interval of the plan document.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct IntervalRow {
    pub(crate) index: usize,
    pub(crate) start_m: f64,
    pub(crate) end_m: f64,
    pub(crate) power_w: f64,
    pub(crate) expected_speed_mps: f64,
    pub(crate) expected_elapsed_s: f64,
    pub(crate) grade: f64,
}

impl Timeline {
    /// The timeline of a plan just made.
    pub fn of(plan: &Plan) -> Self {
        let intervals = plan
            .intervals
            .iter()
            .map(|i| IntervalRow {
                index: i.index,
                start_m: i.start_m,
                end_m: i.end_m,
                power_w: i.power_w,
                expected_speed_mps: i.expected_speed_mps,
                expected_elapsed_s: i.expected_elapsed_s,
                grade: i.grade,
            })
            .collect();
        Self { predicted_time_s: plan.predicted_time_s, intervals, cues: plan.cues.clone() }
    }

    /// The cues as steps by time: (start, end) in s from the start, the
    /// target in W and the cue's text.
    fn steps(&self) -> Vec<Step<'_>> {
        self.cues
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let end_s = self.cues.get(k + 1).map_or(self.predicted_time_s, |next| next.expected_elapsed_s);
                Step {
                    start_s: c.expected_elapsed_s,
                    end_s,
                    target_w: c.target_w,
                    start_m: c.start_m,
                    end_m: c.end_m,
                    announce_at_m: c.announce_at_m,
                    text: &c.text,
                }
            })
            .collect()
    }
}

/// One cue as a step of a workout by time.
#[derive(Debug, Clone, Copy)]
struct Step<'a> {
    start_s: f64,
    end_s: f64,
    target_w: f64,
    start_m: f64,
    end_m: f64,
    announce_at_m: f64,
    text: &'a str,
}

/// The course's positions with distance and elevation: its section starts,
/// then the finish; `None` for a course without positions.
fn route_of(course: &Course) -> Option<Vec<RoutePoint>> {
    let positions = course.route()?;
    let sections = course.sections();
    let ends = sections.iter().map(|s| (s.start_m, s.start_elevation_m));
    let last = sections.last().map(|s| (s.end_m(), s.elevation_at_m(s.end_m())));
    let points: Vec<RoutePoint> = ends
        .chain(last)
        .zip(positions)
        .map(|((distance_m, elevation_m), &(lat_deg, lon_deg))| RoutePoint { distance_m, lat_deg, lon_deg, elevation_m })
        .collect();
    (points.len() >= 2).then_some(points)
}

/// The plan as a file of `format`.
pub fn export(timeline: &Timeline, format: ExportFormat, options: &ExportOptions) -> Result<Vec<u8>, ExportError> {
    if timeline.cues.is_empty() {
        return Err(ExportError::Empty);
    }
    let ftp_w = match options.ftp_w {
        Some(ftp) if !(FTP_RANGE_W.0..=FTP_RANGE_W.1).contains(&ftp) => return Err(ExportError::FtpOutOfRange(ftp)),
        Some(ftp) => Some(ftp),
        None if format.needs_ftp() => return Err(ExportError::FtpNeeded(format)),
        None => None,
    };
    let steps = timeline.steps();
    Ok(match format {
        ExportFormat::Csv => csv::intervals(&timeline.intervals).into_bytes(),
        ExportFormat::Erg => erg::write(&steps, &options.name, erg::Units::Watts, ftp_w).into_bytes(),
        ExportFormat::Mrc => erg::write(&steps, &options.name, erg::Units::PercentOfFtp, ftp_w).into_bytes(),
        ExportFormat::Zwo => zwo::write(&steps, &options.name, ftp_w.unwrap_or(FTP_RANGE_W.1)).into_bytes(),
        ExportFormat::FitWorkout => fit::write(&steps, &options.name),
        ExportFormat::Gpx | ExportFormat::TcxCourse | ExportFormat::FitCourse => {
            let route = options.course.and_then(route_of).ok_or(ExportError::RouteNeeded(format))?;
            let (intervals, finish_s) = (&timeline.intervals, timeline.predicted_time_s);
            match format {
                ExportFormat::Gpx => gpx::write(&steps, &route, &options.name).into_bytes(),
                ExportFormat::TcxCourse => tcx::write(&steps, &route, intervals, finish_s, &options.name).into_bytes(),
                _ => fit::write_course(&steps, &route, intervals, finish_s, &options.name),
            }
        }
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A timeline of three cues over 600 s: 300 W for 100 s, 250 W, 320 W.
    pub(crate) fn timeline() -> Timeline {
        let cue = |start_m: f64, end_m: f64, target_w: f64, t: f64, text: &str| Cue {
            start_m,
            end_m,
            announce_at_m: (start_m - 10.0).max(0.0),
            target_w,
            expected_elapsed_s: t,
            text: text.into(),
        };
        let row = |index, start_m, end_m, power_w, t| IntervalRow {
            index,
            start_m,
            end_m,
            power_w,
            expected_speed_mps: 10.0,
            expected_elapsed_s: t,
            grade: 0.01,
        };
        Timeline {
            predicted_time_s: 600.0,
            intervals: vec![row(0, 0.0, 1000.0, 301.0, 0.0), row(1, 1000.0, 3000.0, 249.0, 100.0), row(2, 3000.0, 6000.0, 321.0, 350.0)],
            cues: vec![
                cue(0.0, 1000.0, 300.0, 0.0, "300 watts for 1000 metres"),
                cue(1000.0, 3000.0, 250.0, 100.0, "250 watts, \"easy\" & <steady>"),
                cue(3000.0, 6000.0, 320.0, 350.0, "320 watts, climbing"),
            ],
        }
    }

    #[test]
    fn formats_round_trip_their_names() {
        for f in ExportFormat::ALL {
            assert_eq!(f.name().parse::<ExportFormat>(), Ok(f));
        }
        assert!(matches!("fit".parse::<ExportFormat>(), Err(ExportError::UnknownFormat(_))));
    }

    #[test]
    fn relative_formats_need_a_sane_ftp() {
        let t = timeline();
        let options = |ftp_w| ExportOptions { name: "p".into(), ftp_w, course: None };
        assert_eq!(export(&t, ExportFormat::Zwo, &options(None)), Err(ExportError::FtpNeeded(ExportFormat::Zwo)));
        assert_eq!(export(&t, ExportFormat::Mrc, &options(Some(5000.0))), Err(ExportError::FtpOutOfRange(5000.0)));
        assert!(export(&t, ExportFormat::Erg, &options(None)).is_ok());
        assert_eq!(export(&t, ExportFormat::Gpx, &options(None)), Err(ExportError::RouteNeeded(ExportFormat::Gpx)));
    }
}
