//! ISYBAU XML 2013 (the German federal exchange format for sewer condition data): one
//! `Zustandsdatenkollektiv` with one optical inspection (`Rohrleitung`, a Haltung) per
//! segment, observations as `RZustand` rows in DIN EN 13508-2:2011 codes. Written with
//! quick-xml; the layout follows the official sample, and tests validate the output against
//! the official XSD (vendored in tests/fixtures/isybau-2013/). EN 13508-2 reports only: the
//! format carries EN codes.

use super::model::{hms, Observation, Report, SegmentReport, Standard, SurveyDirection};
use quick_xml::events::{BytesDecl, BytesText, Event};
use quick_xml::Writer;
use std::io;

const NAMESPACE: &str = "http://www.ofd-hannover.la/Identifikation";
/// Kodiersystem 8: DIN EN 13508-2:2011 without national specifications (U102).
const KODIERSYSTEM_EN13508_2011: &str = "8";
/// Regelwerk 5: Arbeitshilfen Abwasser (ISYBAU 2013).
const REGELWERK_ISYBAU_2013: &str = "5";
/// Timecode frames (the 8-digit HHMMSSFF) at the PAL video rate.
const TIMECODE_FPS: f64 = 25.0;

type W = Writer<Vec<u8>>;

fn leaf(w: &mut W, name: &str, text: &str) -> io::Result<()> {
    w.create_element(name)
        .write_text_content(BytesText::new(text))?;
    Ok(())
}

fn node(w: &mut W, name: &str, inner: impl FnOnce(&mut W) -> io::Result<()>) -> io::Result<()> {
    w.create_element(name).write_inner_content(inner)?;
    Ok(())
}

/// The ISYBAU material code (G102) for a profile's material, when one fits.
pub fn material_code(material: &str) -> Option<&'static str> {
    let m = material.trim().to_ascii_lowercase();
    Some(match m.as_str() {
        "concrete" | "beton" => "B",
        "clay" | "vitrified clay" | "stoneware" | "steinzeug" => "STZ",
        "plastic" => "KST",
        "pvc" => "PVC",
        "pe" | "polyethylene" => "PE",
        "pp" | "polypropylene" => "PP",
        "brick" | "masonry" => "MA",
        "cast iron" => "GG",
        "steel" => "ST",
        "grp" => "GFK",
        _ => return None,
    })
}

/// `HHMMSSFF` of a video time.
fn timecode(t_s: f64) -> String {
    let frames = ((t_s.max(0.0).fract()) * TIMECODE_FPS).floor() as u32;
    format!("{}{frames:02}", hms(t_s).replace(':', ""))
}

/// The ISYBAU XML 2013 document of `report`; `Err` for a PACP report (the format is EN).
pub fn write_isybau(report: &Report) -> Result<String, String> {
    if report.standard != Standard::En13508 {
        return Err(
            "ISYBAU XML carries EN 13508-2 codes; make the report with --standard \
                    en13508"
                .into(),
        );
    }
    document(report).map_err(|e| format!("writing ISYBAU XML: {e}"))
}

fn document(r: &Report) -> io::Result<String> {
    let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
    w.write_event(Event::Decl(BytesDecl::new(
        "1.0",
        Some("UTF-8"),
        Some("yes"),
    )))?;
    let date = r
        .segments
        .first()
        .map_or(String::new(), |s| s.header.date.clone());
    w.create_element("Identifikation")
        .with_attribute(("xmlns", NAMESPACE))
        .write_inner_content(|w| {
            leaf(w, "Version", "2013-02")?;
            node(w, "Admindaten", |w| {
                node(w, "Liegenschaft", |w| {
                    // The federal property register's number and name are not pipescout's
                    // to know: the pipe's name stands for both.
                    leaf(w, "Liegenschaftsnummer", &r.profile)?;
                    leaf(w, "Liegenschaftsbezeichnung", &r.profile)
                })
            })?;
            node(w, "Datenkollektive", |w| {
                leaf(w, "Datenstatus", "1")?;
                leaf(w, "Erstellungsdatum", &date)?;
                leaf(
                    w,
                    "Kommentar",
                    &format!(
                        "pipescout survey report; chainages: {}",
                        r.chainages.describe()
                    ),
                )?;
                kennungen(w, &date)?;
                node(w, "Zustandsdatenkollektiv", |w| {
                    leaf(w, "Kennung", "ZUS01")?;
                    leaf(w, "Beschreibung", &format!("Survey of {}", r.profile))?;
                    auftraege(w, r, &date)?;
                    for s in &r.segments {
                        segment(w, s)?;
                    }
                    Ok(())
                })
            })
        })?;
    // quick-xml escapes all text; the bytes are UTF-8 built from Rust strings.
    String::from_utf8(w.into_inner()).map_err(io::Error::other)
}

fn kennungen(w: &mut W, date: &str) -> io::Result<()> {
    node(w, "Kennungen", |w| {
        node(w, "Kollektiv", |w| {
            leaf(w, "Kennung", "ZUS01")?;
            leaf(w, "Kollektivart", "2")?;
            node(w, "Kollektiveigenschaft", |w| {
                node(w, "Zustandsdaten", |w| {
                    leaf(w, "Inspektion", "1")?;
                    leaf(w, "Dichtheit", "0")?;
                    leaf(w, "Film", "0")
                })
            })?;
            leaf(w, "Regelwerk", REGELWERK_ISYBAU_2013)?;
            leaf(w, "Bearbeitungsstand", date)
        })
    })
}

fn auftraege(w: &mut W, r: &Report, date: &str) -> io::Result<()> {
    node(w, "Auftraege", |w| {
        node(w, "Auftrag", |w| {
            leaf(w, "Auftragsbezeichnung", "DIN EN 13508-2:2011")?;
            leaf(w, "Auftragskennung", "1")?;
            leaf(w, "Auftragsart", "1")?;
            leaf(w, "Inspektionsort", &r.profile)?;
            leaf(w, "Kodiersystem", KODIERSYSTEM_EN13508_2011)?;
            leaf(w, "Systemname", "pipescout")?;
            leaf(w, "Version", env!("CARGO_PKG_VERSION"))?;
            leaf(w, "InspektionsdatumEnde", date)
        })
    })
}

fn segment(w: &mut W, s: &SegmentReport) -> io::Result<()> {
    let h = &s.header;
    node(w, "InspizierteAbwassertechnischeAnlage", |w| {
        leaf(w, "Objektbezeichnung", &h.id)?;
        leaf(w, "Anlagentyp", "1")?;
        node(w, "OptischeInspektion", |w| {
            leaf(w, "Auftragskennung", "1")?;
            leaf(w, "Inspektionsdatum", &h.date)?;
            leaf(w, "Inspektionsverfahren", "0")?;
            if let Some(op) = &h.operator {
                leaf(w, "NameUntersucher", op)?;
            }
            leaf(w, "Uhrzeit", &h.time)?;
            let mut remarks = vec![format!("profile {}", h.profile)];
            if h.direction.is_none() {
                remarks.push("direction of flow not in the profile: O assumed".into());
            }
            if let Some(m) = h.material.as_deref().filter(|m| material_code(m).is_none()) {
                remarks.push(format!("material {m}"));
            }
            leaf(w, "Bemerkung", &remarks.join("; "))?;
            node(w, "Rohrleitung", |w| pipe(w, s))
        })
    })
}

fn pipe(w: &mut W, s: &SegmentReport) -> io::Result<()> {
    let h = &s.header;
    leaf(w, "Rohrleitungstyp", "0")?;
    let direction = match h.direction {
        Some(SurveyDirection::Upstream) => "U",
        _ => "O",
    };
    leaf(w, "Inspektionsrichtung", direction)?;
    // BezugspunktLage 2: distances from the inside of the start node's wall.
    leaf(w, "BezugspunktLage", "2")?;
    leaf(
        w,
        "Inspektionslaenge",
        &format!("{:.2}", h.length_surveyed_m),
    )?;
    // Inspektionsart 2: a self-propelled camera; ArtVideoreferenz 1: timecode.
    leaf(w, "Inspektionsart", "2")?;
    leaf(w, "ArtVideoreferenz", "1")?;
    node(w, "RGrunddaten", |w| {
        leaf(w, "KnotenZulauf", &h.upstream_manhole)?;
        leaf(w, "KnotenZulaufTyp", "0")?;
        leaf(w, "KnotenAblauf", &h.downstream_manhole)?;
        leaf(w, "KnotenAblaufTyp", "0")?;
        let dn = format!("{:.0}", h.diameter_mm);
        leaf(w, "Profilhoehe", &dn)?;
        leaf(w, "Profilbreite", &dn)?;
        leaf(w, "Profilart", "0")?;
        if let Some(code) = h.material.as_deref().and_then(material_code) {
            leaf(w, "Material", code)?;
        }
        if let Some(l) = h.joint_length_m {
            leaf(w, "Regeleinzelrohrlaenge", &format!("{l:.2}"))?;
        }
        Ok(())
    })?;
    node(w, "Inspektionsdaten", |w| {
        s.observations.iter().try_for_each(|o| observation(w, o))
    })
}

fn observation(w: &mut W, o: &Observation) -> io::Result<()> {
    node(w, "RZustand", |w| {
        leaf(w, "Station", &format!("{:.2}", o.distance_m))?;
        leaf(w, "Timecode", &timecode(o.video_time_s))?;
        leaf(w, "InspektionsKode", &o.code)?;
        if let Some(c) = &o.characterisation1 {
            leaf(w, "Charakterisierung1", c)?;
        }
        if let Some(c) = &o.characterisation2 {
            leaf(w, "Charakterisierung2", c)?;
        }
        if o.frame.is_some() {
            leaf(w, "Verbindung", if o.at_joint { "1" } else { "0" })?;
        }
        if let Some(q) = o.intrusion_pct {
            leaf(w, "Quantifizierung1Numerisch", &format!("{q:.2}"))?;
        }
        if let Some(c) = o.continuous {
            leaf(w, "Streckenschaden", if c.finish { "B" } else { "A" })?;
            leaf(w, "StreckenschadenLfdNr", &c.number.to_string())?;
        }
        if let Some(h) = o.clock_from {
            leaf(w, "PositionVon", &format!("{h:02}"))?;
        }
        if let Some(h) = o.clock_to {
            leaf(w, "PositionBis", &format!("{h:02}"))?;
        }
        if let Some(p) = &o.snapshot {
            leaf(w, "Fotodatei", p)?;
        }
        let mut remarks: Vec<String> = o.remark.iter().cloned().collect();
        if let Some(r) = o.range_m {
            remarks.push(format!("range {r:.2} m"));
        }
        if !remarks.is_empty() {
            leaf(w, "Kommentar", &remarks.join("; "))?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timecodes_are_hhmmssff_at_25_frames() {
        assert_eq!(timecode(0.0), "00000000");
        assert_eq!(timecode(3725.5), "01020512");
    }

    #[test]
    fn materials_map_to_isybau_codes() {
        assert_eq!(material_code("Concrete"), Some("B"));
        assert_eq!(material_code("clay"), Some("STZ"));
        assert_eq!(material_code("unobtainium"), None);
    }
}
