// Unit tier: muparser-backed displacement fields and their finite-difference derivatives.
#include <cmath>

#include "core/expression.hpp"
#include "test_support.hpp"

using namespace ccmpd;

TEST(ExpressionField, EvaluatesWithParamsAndConditionals) {
  auto f = ExpressionField::compile({"x < X1 ? a*x : a*X1", "x*y + z^2"}, {{"a", 2.0}, {"X1", 3.0}});
  ASSERT_TRUE(f.ok());
  EXPECT_DOUBLE_EQ(f->value(0, 1.5), 3.0);
  EXPECT_DOUBLE_EQ(f->value(0, 7.0), 6.0);
  EXPECT_DOUBLE_EQ(f->value(1, 2.0, 3.0, 4.0), 22.0);
  auto g = ExpressionField::compile({"(x <= 1 && y > 0) || x > 5 ? 1 : 0"}, {});
  ASSERT_TRUE(g.ok());
  EXPECT_DOUBLE_EQ(g->value(0, 1.0, 1.0), 1.0);
  EXPECT_DOUBLE_EQ(g->value(0, 2.0, 1.0), 0.0);
  EXPECT_DOUBLE_EQ(g->value(0, 6.0, -1.0), 1.0);
}

TEST(ExpressionField, ParseErrorsNameTheComponent) {
  auto f = ExpressionField::compile({"x", "x +* 2"}, {});
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.errors().front().pointer, "/displacement/u/1");
  auto g = ExpressionField::compile({"a*x"}, {});
  ASSERT_FALSE(g.ok());
  EXPECT_EQ(g.errors().front().pointer, "/displacement/u/0");
  auto h = ExpressionField::compile({"x"}, {{"x", 1.0}});
  ASSERT_FALSE(h.ok());
  EXPECT_EQ(h.errors().front().pointer, "/displacement/params/x");
  auto k = ExpressionField::compile({"x"}, {{"bad name", 1.0}});
  ASSERT_FALSE(k.ok());
  EXPECT_EQ(k.errors().front().pointer, "/displacement/params/bad name");
}

TEST(ExpressionField, FiniteDifferenceDerivativesAreExactForLowDegreePolynomials) {
  auto f = ExpressionField::compile({"a*x^3 + b*x^2*y - y^3/6 + 5"}, {{"a", 1e-5}, {"b", 3e-4}});
  ASSERT_TRUE(f.ok());
  const std::array<double, 3> at{20.5, 1.25, 0.0};
  const double h = 0.25;
  EXPECT_NEAR(f->derivative(0, 0, 3, at, h), 6e-5, 1e-13);  // rounding ~ 50 eps |f| / h^3
  EXPECT_NEAR(f->derivative(0, 0, 2, at, h), 6e-5 * 20.5 + 2 * 3e-4 * 1.25, 1e-13);
  EXPECT_NEAR(f->derivative(0, 1, 1, at, h), 3e-4 * 20.5 * 20.5 - 1.25 * 1.25 / 2, 1e-12);
  EXPECT_NEAR(f->mixed_second(0, 0, 1, at, h), 2 * 3e-4 * 20.5, 1e-12);
  auto copy = f->clone();
  EXPECT_DOUBLE_EQ(copy.value(0, 1.0, 2.0), f->value(0, 1.0, 2.0));
}
