//! [`closed_set!`]: an enum of named values (a closed set parsed from files, flags and result rows)
//! with its list and its names written once.
//!
//! Each variant is written with its name beside it; the macro gives the enum `ALL` (every value, in
//! the order written), `name()` (a `const fn`), `from_name()` and `Display`. Written
//! `enum Name: "what it is"`, it also gives `FromStr`, whose error names the set and lists every
//! name (`unknown what it is 'x' (expected one of: a, b, c)`), as `CoreError::Parse` does. What stays by hand is what differs between
//! sets: extra derives (serde, `Default`), a typed `FromStr` error, and labels for tables.

/// Define a closed set of named values. See the [module](crate::closed_set) documentation.
///
/// ```
/// ecnp_core::closed_set! {
///     /// A colour.
///     pub enum Colour {
///         /// Red.
///         Red => "red",
///         /// Green.
///         Green => "green",
///     }
/// }
/// assert_eq!(Colour::ALL, [Colour::Red, Colour::Green]);
/// assert_eq!(Colour::Green.name(), "green");
/// assert_eq!(Colour::from_name("red"), Some(Colour::Red));
/// assert_eq!(Colour::from_name("blue"), None);
/// assert_eq!(Colour::Red.to_string(), "red");
///
/// ecnp_core::closed_set! {
///     /// A shape, parsed from a flag.
///     pub enum Shape: "shape" {
///         /// Round.
///         Circle => "circle",
///         /// Four sides.
///         Square => "square",
///     }
/// }
/// assert_eq!("square".parse::<Shape>(), Ok(Shape::Square));
/// assert_eq!("cube".parse::<Shape>(), Err("unknown shape 'cube' (expected one of: circle, square)".to_string()));
/// ```
#[macro_export]
macro_rules! closed_set {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident : $what:literal {
            $( $(#[$vmeta:meta])* $variant:ident => $text:literal ),+ $(,)?
        }
    ) => {
        $crate::closed_set! {
            $(#[$meta])*
            $vis enum $name {
                $( $(#[$vmeta])* $variant => $text ),+
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = String;

            fn from_str(s: &str) -> Result<$name, String> {
                $name::from_name(s).ok_or_else(|| format!("unknown {} '{s}' (expected one of: {})", $what, $name::names(", ")))
            }
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident => $text:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant ),+
        }

        impl $name {
            /// Every value, in the order the set is written.
            pub const ALL: [$name; [$($text),+].len()] = [$($name::$variant),+];

            /// Its name in files, flags and result rows.
            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $text ),+
                }
            }

            /// The value named `name`, if there is one.
            pub fn from_name(name: &str) -> Option<$name> {
                $name::ALL.into_iter().find(|v| v.name() == name)
            }

            /// Every name, in order, joined by `sep` (for error messages).
            pub fn names(sep: &str) -> String {
                $name::ALL.map($name::name).join(sep)
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}
