//! Natural captions for clips that only carry a content label ("walk") and a style label
//! ("tired"), e.g. "a person walks forward tiredly", "someone waves their left hand like an old
//! man", "an exhausted person walks straight ahead".
//!
//! Train and val clips get three captions from three templates. Test clips get those three plus
//! two captions in *held-out wordings* (verb phrases, adverbs and templates that no train or val
//! caption uses), so that generalisation to unseen text can be measured.

use crate::humanml3d::Caption;

/// Verb phrases (third person) of one content label.
struct Content {
    labels: &'static [&'static str],
    phrases: &'static [&'static str],
    held_out: &'static [&'static str],
}

/// Ways to say one style.
struct Style {
    labels: &'static [&'static str],
    adverbs: &'static [&'static str],
    likes: &'static [&'static str],
    adjectives: &'static [&'static str],
    held_out_adverbs: &'static [&'static str],
    held_out_adjectives: &'static [&'static str],
}

const CONTENTS: &[Content] = &[
    Content {
        labels: &["walk"],
        phrases: &["walks forward", "walks straight ahead", "walks ahead"],
        held_out: &["strolls forward", "takes a walk straight ahead"],
    },
    Content {
        labels: &["run"],
        phrases: &["runs forward", "jogs straight ahead", "runs ahead"],
        held_out: &["goes for a run straight ahead", "runs in a straight line"],
    },
    Content {
        labels: &["dash"],
        phrases: &["dashes forward", "sprints straight ahead", "runs forward very fast"],
        held_out: &["makes a quick dash ahead", "rushes forward at full speed"],
    },
    Content {
        labels: &["walk-back"],
        phrases: &["walks backward", "walks backwards", "steps back several times"],
        held_out: &["moves backward on foot", "retreats by walking backwards"],
    },
    // Bandai-Namco's walk-left/right clips head diagonally forward (about 35 degrees off
    // straight ahead) while turning slightly.
    Content {
        labels: &["walk-left"],
        phrases: &["walks forward to the left", "walks diagonally to the left", "walks ahead and to the left"],
        held_out: &["heads diagonally forward to the left", "moves ahead toward the left on foot"],
    },
    Content {
        labels: &["walk-right"],
        phrases: &["walks forward to the right", "walks diagonally to the right", "walks ahead and to the right"],
        held_out: &["heads diagonally forward to the right", "moves ahead toward the right on foot"],
    },
    Content {
        labels: &["walk-turn-left"],
        phrases: &["walks and turns left", "walks forward and turns to the left", "turns left while walking"],
        held_out: &["makes a left turn while walking", "walks along and veers to the left"],
    },
    Content {
        labels: &["walk-turn-right"],
        phrases: &["walks and turns right", "walks forward and turns to the right", "turns right while walking"],
        held_out: &["makes a right turn while walking", "walks along and veers to the right"],
    },
    Content {
        labels: &["bow"],
        phrases: &["bows", "takes a bow", "bows forward"],
        held_out: &["bends forward in a bow", "bends at the waist to bow"],
    },
    // In dataset 1, "bye" and "guide" use the right hand, "byebye" both hands, and "respond"
    // raises the left hand (measured on the converted clips).
    Content {
        labels: &["bye"],
        phrases: &[
            "waves goodbye with the right hand",
            "waves the right hand to say goodbye",
            "says goodbye with a wave of the right hand",
        ],
        held_out: &["bids farewell with the right hand", "waves farewell with the right hand"],
    },
    Content {
        labels: &["byebye"],
        phrases: &["waves goodbye with both hands", "waves both hands to say bye bye", "says bye bye with both hands"],
        held_out: &["bids farewell with both hands", "waves farewell with both arms"],
    },
    Content {
        labels: &["guide"],
        phrases: &["points the way with the right hand", "guides someone with the right hand", "shows someone the way with the right hand"],
        held_out: &["directs someone with a right hand gesture", "indicates the direction with the right arm"],
    },
    Content {
        labels: &["respond"],
        phrases: &["raises the left hand to respond", "responds by lifting the left hand", "answers someone by raising the left hand"],
        held_out: &["replies with a raised left hand", "acknowledges someone with the left hand"],
    },
    Content {
        labels: &["call"],
        phrases: &["calls out to someone", "calls someone over", "beckons someone to come"],
        held_out: &["summons someone", "shouts to someone to come over"],
    },
    Content {
        labels: &["punch"],
        phrases: &["throws a punch", "punches forward", "punches with a fist"],
        held_out: &["strikes with a fist", "jabs forward"],
    },
    Content {
        labels: &["kick"],
        phrases: &["kicks", "kicks forward", "throws a kick"],
        held_out: &["strikes with a leg", "kicks out with a foot"],
    },
    Content {
        labels: &["slash"],
        phrases: &["slashes with a sword", "swings a sword", "makes a slashing motion"],
        held_out: &["cuts with a blade", "strikes with a sword"],
    },
    Content {
        labels: &["dance-long", "dance-short", "dance"],
        phrases: &["dances", "dances around", "performs a dance"],
        held_out: &["moves to music", "does a little dance"],
    },
    Content {
        labels: &["wave-both-hands"],
        phrases: &["waves both hands", "waves with both hands", "waves both arms"],
        held_out: &["waves two hands in the air", "greets someone with both hands"],
    },
    Content {
        labels: &["wave-left-hand"],
        phrases: &["waves their left hand", "waves with the left hand", "waves the left hand"],
        held_out: &["lifts the left hand and waves", "greets someone with the left hand"],
    },
    Content {
        labels: &["wave-right-hand"],
        phrases: &["waves their right hand", "waves with the right hand", "waves the right hand"],
        held_out: &["lifts the right hand and waves", "greets someone with the right hand"],
    },
    Content {
        labels: &["raise-up-both-hands"],
        phrases: &["raises both hands", "raises both hands up", "lifts both arms up"],
        held_out: &["puts both hands up in the air", "holds both arms up high"],
    },
    Content {
        labels: &["raise-up-left-hand"],
        phrases: &["raises the left hand", "raises their left hand up", "lifts the left arm up"],
        held_out: &["puts the left hand up in the air", "holds the left arm up high"],
    },
    Content {
        labels: &["raise-up-right-hand"],
        phrases: &["raises the right hand", "raises their right hand up", "lifts the right arm up"],
        held_out: &["puts the right hand up in the air", "holds the right arm up high"],
    },
];

const STYLES: &[Style] = &[
    Style {
        labels: &["normal"],
        adverbs: &["", "normally", "in a normal way"],
        likes: &["", "calmly", "in an ordinary manner"],
        adjectives: &["", "calm", "regular"],
        held_out_adverbs: &["casually"],
        held_out_adjectives: &["ordinary"],
    },
    Style {
        labels: &["happy"],
        adverbs: &["happily", "cheerfully", "joyfully"],
        likes: &["in a happy mood", "with joy", "like a happy person"],
        adjectives: &["happy", "cheerful", "joyful"],
        held_out_adverbs: &["gleefully"],
        held_out_adjectives: &["delighted"],
    },
    Style {
        labels: &["sad"],
        adverbs: &["sadly", "gloomily", "sorrowfully"],
        likes: &["in a sad way", "with sadness", "like a sad person"],
        adjectives: &["sad", "gloomy", "sorrowful"],
        held_out_adverbs: &["miserably"],
        held_out_adjectives: &["unhappy"],
    },
    Style {
        labels: &["angry"],
        adverbs: &["angrily", "furiously", "in an angry way"],
        likes: &["with anger", "in a rage", "like an angry person"],
        adjectives: &["angry", "furious", "mad"],
        held_out_adverbs: &["irately"],
        held_out_adjectives: &["irritated"],
    },
    Style {
        labels: &["proud"],
        adverbs: &["proudly", "haughtily", "with pride"],
        likes: &["with the chest out", "in a proud way", "like a proud person"],
        adjectives: &["proud", "haughty", "arrogant"],
        held_out_adverbs: &["boastfully"],
        held_out_adjectives: &["smug"],
    },
    Style {
        labels: &["not-confident"],
        adverbs: &["timidly", "shyly", "hesitantly"],
        likes: &["without confidence", "in an unsure way", "like a shy person"],
        adjectives: &["timid", "shy", "insecure"],
        held_out_adverbs: &["nervously"],
        held_out_adjectives: &["hesitant"],
    },
    Style {
        labels: &["masculinity", "masculine"],
        adverbs: &["in a masculine way", "in a manly way", "masculinely"],
        likes: &["like a tough man", "like a macho man", "in a masculine manner"],
        adjectives: &["masculine", "manly", "macho"],
        held_out_adverbs: &["in a butch way"],
        held_out_adjectives: &["burly"],
    },
    Style {
        labels: &["feminine"],
        adverbs: &["in a feminine way", "gracefully", "elegantly"],
        likes: &["like a lady", "in a feminine manner", "like an elegant woman"],
        adjectives: &["feminine", "graceful", "elegant"],
        held_out_adverbs: &["daintily"],
        held_out_adjectives: &["ladylike"],
    },
    Style {
        labels: &["childish"],
        adverbs: &["childishly", "playfully", "in a childish way"],
        likes: &["like a child", "like a little kid", "like a small child"],
        adjectives: &["childish", "playful", "childlike"],
        held_out_adverbs: &["immaturely"],
        held_out_adjectives: &["infantile"],
    },
    Style {
        labels: &["old", "elderly"],
        adverbs: &["stiffly", "frailly", "slowly and stiffly"],
        likes: &["like an old man", "like an elderly person", "like an old woman"],
        adjectives: &["old", "elderly", "aged"],
        held_out_adverbs: &["feebly"],
        held_out_adjectives: &["senior"],
    },
    Style {
        labels: &["tired", "exhausted"],
        adverbs: &["tiredly", "wearily", "sluggishly"],
        likes: &["as if exhausted", "like a tired person", "with no energy left"],
        adjectives: &["tired", "exhausted", "weary"],
        held_out_adverbs: &["drowsily"],
        held_out_adjectives: &["fatigued"],
    },
    Style {
        labels: &["active"],
        adverbs: &["energetically", "actively", "vigorously"],
        likes: &["with lots of energy", "in a lively way", "like an energetic person"],
        adjectives: &["energetic", "lively", "active"],
        held_out_adverbs: &["dynamically"],
        held_out_adjectives: &["vigorous"],
    },
    Style {
        labels: &["musical"],
        adverbs: &["theatrically", "dramatically", "rhythmically"],
        likes: &["like in a musical", "like a stage performer", "like a musical actor"],
        adjectives: &["theatrical", "dramatic", "showy"],
        held_out_adverbs: &["flamboyantly"],
        held_out_adjectives: &["flamboyant"],
    },
    Style {
        labels: &["giant"],
        adverbs: &["heavily", "ponderously", "with heavy steps"],
        likes: &["like a giant", "like a huge heavy giant", "like a big monster"],
        adjectives: &["giant", "huge", "heavy"],
        held_out_adverbs: &["lumberingly"],
        held_out_adjectives: &["enormous"],
    },
    Style {
        labels: &["chimpira"],
        adverbs: &["swaggeringly", "threateningly", "in a thuggish way"],
        likes: &["like a thug", "like a street punk", "like a delinquent"],
        adjectives: &["thuggish", "swaggering", "menacing"],
        held_out_adverbs: &["aggressively"],
        held_out_adjectives: &["rowdy"],
    },
    Style {
        labels: &["youthful"],
        adverbs: &["youthfully", "briskly", "sprightly"],
        likes: &["like a young person", "with youthful energy", "like a teenager"],
        adjectives: &["youthful", "young", "sprightly"],
        held_out_adverbs: &["spryly"],
        held_out_adjectives: &["juvenile"],
    },
];

/// Word -> (lemma, universal POS tag) for every word the templates can produce.
const LEXICON: &[(&str, &str, &str)] = &[
    ("a", "a", "DET"),
    ("an", "a", "DET"),
    ("the", "the", "DET"),
    ("their", "their", "PRON"),
    ("person", "person", "NOUN"),
    ("someone", "someone", "PRON"),
    ("human", "human", "NOUN"),
    ("individual", "individual", "NOUN"),
    ("walks", "walk", "VERB"),
    ("walking", "walk", "VERB"),
    ("walk", "walk", "NOUN"),
    ("strolls", "stroll", "VERB"),
    ("takes", "take", "VERB"),
    ("runs", "run", "VERB"),
    ("run", "run", "NOUN"),
    ("jogs", "jog", "VERB"),
    ("goes", "go", "VERB"),
    ("dashes", "dash", "VERB"),
    ("dash", "dash", "NOUN"),
    ("sprints", "sprint", "VERB"),
    ("makes", "make", "VERB"),
    ("rushes", "rush", "VERB"),
    ("steps", "step", "NOUN"),
    ("moves", "move", "VERB"),
    ("retreats", "retreat", "VERB"),
    ("shuffles", "shuffle", "VERB"),
    ("turns", "turn", "VERB"),
    ("turn", "turn", "NOUN"),
    ("veers", "veer", "VERB"),
    ("bows", "bow", "VERB"),
    ("bow", "bow", "NOUN"),
    ("bends", "bend", "VERB"),
    ("waves", "wave", "VERB"),
    ("wave", "wave", "NOUN"),
    ("says", "say", "VERB"),
    ("say", "say", "VERB"),
    ("bids", "bid", "VERB"),
    ("gestures", "gesture", "VERB"),
    ("gesture", "gesture", "NOUN"),
    ("guide", "guide", "VERB"),
    ("shows", "show", "VERB"),
    ("points", "point", "VERB"),
    ("directs", "direct", "VERB"),
    ("indicates", "indicate", "VERB"),
    ("responds", "respond", "VERB"),
    ("respond", "respond", "VERB"),
    ("answers", "answer", "VERB"),
    ("reacts", "react", "VERB"),
    ("replies", "reply", "VERB"),
    ("acknowledges", "acknowledge", "VERB"),
    ("calls", "call", "VERB"),
    ("call", "call", "NOUN"),
    ("beckons", "beckon", "VERB"),
    ("come", "come", "VERB"),
    ("summons", "summon", "VERB"),
    ("shouts", "shout", "VERB"),
    ("throws", "throw", "VERB"),
    ("punch", "punch", "NOUN"),
    ("punches", "punch", "VERB"),
    ("strikes", "strike", "VERB"),
    ("jabs", "jab", "VERB"),
    ("kicks", "kick", "VERB"),
    ("kick", "kick", "NOUN"),
    ("slashes", "slash", "VERB"),
    ("swings", "swing", "VERB"),
    ("slashing", "slash", "VERB"),
    ("cuts", "cut", "VERB"),
    ("dances", "dance", "VERB"),
    ("dance", "dance", "NOUN"),
    ("performs", "perform", "VERB"),
    ("does", "do", "VERB"),
    ("raises", "raise", "VERB"),
    ("lifts", "lift", "VERB"),
    ("puts", "put", "VERB"),
    ("holds", "hold", "VERB"),
    ("greets", "greet", "VERB"),
    ("forward", "forward", "ADV"),
    ("straight", "straight", "ADV"),
    ("ahead", "ahead", "ADV"),
    ("backward", "backward", "ADV"),
    ("backwards", "backwards", "ADV"),
    ("back", "back", "ADV"),
    ("sideways", "sideways", "ADV"),
    ("around", "around", "ADV"),
    ("up", "up", "ADV"),
    ("high", "high", "ADV"),
    ("over", "over", "ADV"),
    ("out", "out", "ADV"),
    ("along", "along", "ADV"),
    ("bye", "bye", "INTJ"),
    ("goodbye", "goodbye", "NOUN"),
    ("farewell", "farewell", "NOUN"),
    ("left", "left", "ADJ"),
    ("right", "right", "ADJ"),
    ("both", "both", "DET"),
    ("two", "two", "NUM"),
    ("several", "several", "ADJ"),
    ("times", "time", "NOUN"),
    ("side", "side", "NOUN"),
    ("foot", "foot", "NOUN"),
    ("line", "line", "NOUN"),
    ("speed", "speed", "NOUN"),
    ("full", "full", "ADJ"),
    ("quick", "quick", "ADJ"),
    ("very", "very", "ADV"),
    ("fast", "fast", "ADV"),
    ("waist", "waist", "NOUN"),
    ("big", "big", "ADJ"),
    ("little", "little", "ADJ"),
    ("hand", "hand", "NOUN"),
    ("hands", "hand", "NOUN"),
    ("arm", "arm", "NOUN"),
    ("arms", "arm", "NOUN"),
    ("leg", "leg", "NOUN"),
    ("fist", "fist", "NOUN"),
    ("sword", "sword", "NOUN"),
    ("blade", "blade", "NOUN"),
    ("motion", "motion", "NOUN"),
    ("music", "music", "NOUN"),
    ("air", "air", "NOUN"),
    ("way", "way", "NOUN"),
    ("direction", "direction", "NOUN"),
    ("manner", "manner", "NOUN"),
    ("mood", "mood", "NOUN"),
    ("to", "to", "ADP"),
    ("with", "with", "ADP"),
    ("in", "in", "ADP"),
    ("at", "at", "ADP"),
    ("for", "for", "ADP"),
    ("on", "on", "ADP"),
    ("like", "like", "ADP"),
    ("as", "as", "SCONJ"),
    ("if", "if", "SCONJ"),
    ("while", "while", "SCONJ"),
    ("and", "and", "CCONJ"),
    ("no", "no", "DET"),
    ("of", "of", "ADP"),
    ("by", "by", "ADP"),
    ("forth", "forth", "ADV"),
    ("diagonally", "diagonally", "ADV"),
    ("heads", "head", "VERB"),
    ("toward", "toward", "ADP"),
    ("response", "response", "NOUN"),
    ("raising", "raise", "VERB"),
    ("lifting", "lift", "VERB"),
    ("raised", "raise", "VERB"),
    ("guides", "guide", "VERB"),
    ("energetically", "energetically", "ADV"),
    ("normally", "normally", "ADV"),
    ("normal", "normal", "ADJ"),
    ("calmly", "calmly", "ADV"),
    ("ordinary", "ordinary", "ADJ"),
    ("calm", "calm", "ADJ"),
    ("regular", "regular", "ADJ"),
    ("casually", "casually", "ADV"),
    ("happily", "happily", "ADV"),
    ("cheerfully", "cheerfully", "ADV"),
    ("joyfully", "joyfully", "ADV"),
    ("happy", "happy", "ADJ"),
    ("joy", "joy", "NOUN"),
    ("cheerful", "cheerful", "ADJ"),
    ("joyful", "joyful", "ADJ"),
    ("gleefully", "gleefully", "ADV"),
    ("delighted", "delighted", "ADJ"),
    ("sadly", "sadly", "ADV"),
    ("gloomily", "gloomily", "ADV"),
    ("sorrowfully", "sorrowfully", "ADV"),
    ("sad", "sad", "ADJ"),
    ("sadness", "sadness", "NOUN"),
    ("gloomy", "gloomy", "ADJ"),
    ("sorrowful", "sorrowful", "ADJ"),
    ("miserably", "miserably", "ADV"),
    ("unhappy", "unhappy", "ADJ"),
    ("angrily", "angrily", "ADV"),
    ("furiously", "furiously", "ADV"),
    ("angry", "angry", "ADJ"),
    ("anger", "anger", "NOUN"),
    ("rage", "rage", "NOUN"),
    ("furious", "furious", "ADJ"),
    ("mad", "mad", "ADJ"),
    ("irately", "irately", "ADV"),
    ("irritated", "irritated", "ADJ"),
    ("proudly", "proudly", "ADV"),
    ("haughtily", "haughtily", "ADV"),
    ("pride", "pride", "NOUN"),
    ("chest", "chest", "NOUN"),
    ("proud", "proud", "ADJ"),
    ("haughty", "haughty", "ADJ"),
    ("arrogant", "arrogant", "ADJ"),
    ("boastfully", "boastfully", "ADV"),
    ("smug", "smug", "ADJ"),
    ("timidly", "timidly", "ADV"),
    ("shyly", "shyly", "ADV"),
    ("hesitantly", "hesitantly", "ADV"),
    ("without", "without", "ADP"),
    ("confidence", "confidence", "NOUN"),
    ("unsure", "unsure", "ADJ"),
    ("shy", "shy", "ADJ"),
    ("timid", "timid", "ADJ"),
    ("insecure", "insecure", "ADJ"),
    ("nervously", "nervously", "ADV"),
    ("hesitant", "hesitant", "ADJ"),
    ("masculine", "masculine", "ADJ"),
    ("manly", "manly", "ADJ"),
    ("masculinely", "masculinely", "ADV"),
    ("tough", "tough", "ADJ"),
    ("man", "man", "NOUN"),
    ("macho", "macho", "ADJ"),
    ("butch", "butch", "ADJ"),
    ("burly", "burly", "ADJ"),
    ("feminine", "feminine", "ADJ"),
    ("gracefully", "gracefully", "ADV"),
    ("elegantly", "elegantly", "ADV"),
    ("lady", "lady", "NOUN"),
    ("elegant", "elegant", "ADJ"),
    ("woman", "woman", "NOUN"),
    ("graceful", "graceful", "ADJ"),
    ("daintily", "daintily", "ADV"),
    ("ladylike", "ladylike", "ADJ"),
    ("childishly", "childishly", "ADV"),
    ("playfully", "playfully", "ADV"),
    ("childish", "childish", "ADJ"),
    ("child", "child", "NOUN"),
    ("kid", "kid", "NOUN"),
    ("small", "small", "ADJ"),
    ("playful", "playful", "ADJ"),
    ("childlike", "childlike", "ADJ"),
    ("immaturely", "immaturely", "ADV"),
    ("infantile", "infantile", "ADJ"),
    ("stiffly", "stiffly", "ADV"),
    ("frailly", "frailly", "ADV"),
    ("slowly", "slowly", "ADV"),
    ("old", "old", "ADJ"),
    ("elderly", "elderly", "ADJ"),
    ("aged", "aged", "ADJ"),
    ("feebly", "feebly", "ADV"),
    ("senior", "senior", "ADJ"),
    ("tiredly", "tiredly", "ADV"),
    ("wearily", "wearily", "ADV"),
    ("sluggishly", "sluggishly", "ADV"),
    ("exhausted", "exhausted", "ADJ"),
    ("tired", "tired", "ADJ"),
    ("energy", "energy", "NOUN"),
    ("weary", "weary", "ADJ"),
    ("drowsily", "drowsily", "ADV"),
    ("fatigued", "fatigued", "ADJ"),
    ("actively", "actively", "ADV"),
    ("vigorously", "vigorously", "ADV"),
    ("lots", "lot", "NOUN"),
    ("lively", "lively", "ADJ"),
    ("energetic", "energetic", "ADJ"),
    ("active", "active", "ADJ"),
    ("dynamically", "dynamically", "ADV"),
    ("vigorous", "vigorous", "ADJ"),
    ("theatrically", "theatrically", "ADV"),
    ("dramatically", "dramatically", "ADV"),
    ("rhythmically", "rhythmically", "ADV"),
    ("musical", "musical", "NOUN"),
    ("stage", "stage", "NOUN"),
    ("performer", "performer", "NOUN"),
    ("actor", "actor", "NOUN"),
    ("theatrical", "theatrical", "ADJ"),
    ("dramatic", "dramatic", "ADJ"),
    ("showy", "showy", "ADJ"),
    ("flamboyantly", "flamboyantly", "ADV"),
    ("flamboyant", "flamboyant", "ADJ"),
    ("heavily", "heavily", "ADV"),
    ("ponderously", "ponderously", "ADV"),
    ("heavy", "heavy", "ADJ"),
    ("giant", "giant", "NOUN"),
    ("huge", "huge", "ADJ"),
    ("monster", "monster", "NOUN"),
    ("lumberingly", "lumberingly", "ADV"),
    ("enormous", "enormous", "ADJ"),
    ("swaggeringly", "swaggeringly", "ADV"),
    ("threateningly", "threateningly", "ADV"),
    ("thuggish", "thuggish", "ADJ"),
    ("thug", "thug", "NOUN"),
    ("street", "street", "NOUN"),
    ("punk", "punk", "NOUN"),
    ("delinquent", "delinquent", "NOUN"),
    ("swaggering", "swaggering", "ADJ"),
    ("menacing", "menacing", "ADJ"),
    ("aggressively", "aggressively", "ADV"),
    ("rowdy", "rowdy", "ADJ"),
    ("youthfully", "youthfully", "ADV"),
    ("briskly", "briskly", "ADV"),
    ("sprightly", "sprightly", "ADV"),
    ("young", "young", "ADJ"),
    ("youthful", "youthful", "ADJ"),
    ("teenager", "teenager", "NOUN"),
    ("spryly", "spryly", "ADV"),
    ("juvenile", "juvenile", "ADJ"),
];

/// The wordings for a (content, style) pair, or why there are none.
pub fn known_labels(content: &str, style: &str) -> Result<(), String> {
    content_of(content)?;
    style_of(style)?;
    Ok(())
}

fn content_of(label: &str) -> Result<&'static Content, String> {
    CONTENTS.iter().find(|c| c.labels.contains(&label)).ok_or_else(|| format!("no captions for content label '{label}'"))
}

fn style_of(label: &str) -> Result<&'static Style, String> {
    STYLES.iter().find(|s| s.labels.contains(&label)).ok_or_else(|| format!("no captions for style label '{label}'"))
}

/// FNV-1a: a hash that is the same on every machine and Rust version.
pub fn stable_hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf29ce484222325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100000001b3))
}

fn pick<'a>(options: &[&'a str], key: &str, salt: &str) -> &'a str {
    options[(stable_hash(&format!("{key}/{salt}")) % options.len() as u64) as usize]
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    }
}

/// "a" + adjective + noun, or just "a noun" without an adjective.
fn with_adjective(adjective: &str, noun: &str) -> String {
    if adjective.is_empty() {
        format!("{} {noun}", article(noun))
    } else {
        format!("{} {adjective} {noun}", article(adjective))
    }
}

fn sentence(words: &[&str]) -> String {
    words.iter().filter(|w| !w.is_empty()).copied().collect::<Vec<_>>().join(" ") + "."
}

/// Captions for a clip. `key` (the clip id) makes the choice of wording deterministic;
/// `held_out` adds the two test-only wordings; `mirrored` swaps "left" and "right".
pub fn compose(content: &str, style: &str, key: &str, held_out: bool, mirrored: bool) -> Result<Vec<Caption>, String> {
    let c = content_of(content)?;
    let s = style_of(style)?;
    let mut texts = vec![
        sentence(&["a person", pick(c.phrases, key, "vp0"), pick(s.adverbs, key, "adv")]),
        sentence(&["someone", pick(c.phrases, key, "vp1"), pick(s.likes, key, "like")]),
        sentence(&[&with_adjective(pick(s.adjectives, key, "adj"), "person"), pick(c.phrases, key, "vp2")]),
    ];
    if held_out {
        texts.push(sentence(&["a human", pick(c.held_out, key, "h0"), pick(s.held_out_adverbs, key, "h1")]));
        texts.push(sentence(&[&with_adjective(pick(s.held_out_adjectives, key, "h2"), "individual"), pick(c.held_out, key, "h3")]));
    }
    texts.dedup();
    texts
        .into_iter()
        .map(|t| if mirrored { swap_sides(&t) } else { t })
        .map(|text| Ok(Caption { tokens: tokens(&text)?, text, start: 0.0, end: 0.0 }))
        .collect()
}

/// Exchange the words "left" and "right" (HumanML3D's caption mirroring).
pub fn swap_sides(text: &str) -> String {
    text.split(' ')
        .map(|w| {
            let (core, tail) = w.split_at(w.trim_end_matches(|c: char| !c.is_alphanumeric()).len());
            let swapped = match core {
                "left" => "right",
                "right" => "left",
                other => other,
            };
            format!("{swapped}{tail}")
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// HumanML3D-style `lemma/POS` tokens of a caption built from the lexicon.
pub fn tokens(text: &str) -> Result<Vec<String>, String> {
    text.split_whitespace()
        .map(|w| w.trim_matches(|c: char| !c.is_alphanumeric()).to_ascii_lowercase())
        .filter(|w| !w.is_empty())
        .map(|w| {
            LEXICON
                .iter()
                .find(|(word, _, _)| *word == w)
                .map(|(_, lemma, pos)| format!("{lemma}/{pos}"))
                .ok_or_else(|| format!("word '{w}' of caption '{text}' is not in the lexicon"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_label_pair_composes_with_known_words() {
        for c in CONTENTS {
            for s in STYLES {
                for key in ["a", "b", "c", "d", "e", "f"] {
                    let caps = compose(c.labels[0], s.labels[0], key, true, false).unwrap();
                    assert!(caps.len() >= 3);
                    for cap in &caps {
                        assert!(!cap.text.contains("  ") && cap.text.ends_with('.'), "{}", cap.text);
                    }
                }
            }
        }
    }

    #[test]
    fn examples_read_naturally() {
        let caps = compose("walk", "tired", "x", false, false).unwrap();
        assert_eq!(caps.len(), 3);
        assert!(caps[0].text.starts_with("a person walks") || caps[0].text.starts_with("a person jogs"));
        assert!(caps.iter().all(|c| c.is_whole_clip()));
        let mirrored = compose("wave-left-hand", "normal", "x", false, true).unwrap();
        assert!(mirrored.iter().all(|c| c.text.contains("right") && !c.text.contains("left")));
        assert_eq!(
            tokens("a person raises the left hand.").unwrap(),
            ["a/DET", "person/NOUN", "raise/VERB", "the/DET", "left/ADJ", "hand/NOUN"]
        );
    }

    #[test]
    fn held_out_wordings_never_appear_in_training_captions() {
        let train_words: std::collections::HashSet<String> = CONTENTS
            .iter()
            .flat_map(|c| c.phrases.iter())
            .chain(STYLES.iter().flat_map(|s| s.adverbs.iter().chain(s.likes).chain(s.adjectives)))
            .map(|p| p.to_string())
            .collect();
        for c in CONTENTS {
            for h in c.held_out {
                assert!(!train_words.contains(*h), "{h}");
            }
        }
        for s in STYLES {
            for h in s.held_out_adverbs.iter().chain(s.held_out_adjectives) {
                assert!(!train_words.contains(*h), "{h}");
            }
        }
    }

    #[test]
    fn unknown_labels_are_reported() {
        assert!(compose("juggle", "normal", "x", false, false).unwrap_err().contains("juggle"));
    }
}
